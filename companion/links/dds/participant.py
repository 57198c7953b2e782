"""A Cyclone DDS participant for PX4's topics, and the queue that brings samples from
Cyclone's listener threads to one consumer thread.

Unless `CYCLONEDDS_URI` says otherwise, the participant stays on the loopback interface with
unicast discovery (the Micro XRCE-DDS Agent runs on the same computer, and with
UXRCE_DDS_PTCFG = 1 it stays on localhost too): no traffic leaves the machine and loopback,
which carries no multicast, still discovers peers.
"""

from __future__ import annotations

import ctypes
import os
import threading
import time
from typing import Callable

from companion.links.dds import require_cyclonedds

require_cyclonedds()

from cyclonedds.core import DDSException, InstanceState, Policy, Qos, ReadCondition, SampleState, ViewState, WaitSet  # noqa: E402
from cyclonedds.domain import Domain, DomainParticipant  # noqa: E402
from cyclonedds.internal import load_cyclonedds  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402

LOOPBACK_CONFIG = (
    '<CycloneDDS><Domain id="any"><General><Interfaces><NetworkInterface address="127.0.0.1"/></Interfaces>'
    "<AllowMulticast>false</AllowMulticast></General><Discovery><ParticipantIndex>auto</ParticipantIndex>"
    "<MaxAutoParticipantIndex>60</MaxAutoParticipantIndex><Peers><Peer address=\"127.0.0.1\"/></Peers>"
    "</Discovery></Domain></CycloneDDS>")
MAX_TAKE_SAMPLES = 256  # taken from one reader in one drain (the rest wait for the next)
WATCH_TIMEOUT_NS = 200_000_000  # the watcher thread looks at `closing` this often
MAX_DOMAIN_ID = 232  # DDS port mapping: 7400 + 250 * domain must stay a valid port

# PX4's QoS: its readers (in topics) are best effort and volatile; its writers (out topics)
# best effort, transient local, keep last. A best-effort volatile reader matches them.
QOS = Qos(Policy.Reliability.BestEffort, Policy.Durability.Volatile, Policy.History.KeepLast(1))
QOS_QUEUE = Qos(Policy.Reliability.BestEffort, Policy.Durability.Volatile, Policy.History.KeepLast(16))

_domains: dict[int, Domain] = {}  # a Domain configured here must outlive its participants
_users: dict[int, int] = {}  # participants made here per domain, not yet deleted
DDS_LC_FATAL, DDS_LC_ERROR = 1, 2  # Cyclone's log categories (dds/ddsrt/log.h)
_quiet = False


def _quiet_warnings() -> None:
    """Cyclone writes a warning line to stderr for every malformed packet it drops (an invalid
    encapsulation never reaches a reader): a flood of garbage becomes a flood of log lines,
    and a stderr pipe nobody drains would block Cyclone's receive thread. Its log keeps
    errors and fatal messages only; samples that do reach a reader and fail to deserialize are
    counted (`Inbox.undecodable`)."""
    global _quiet
    if not _quiet:
        lib = load_cyclonedds()
        if lib is not None:
            lib.dds_set_log_mask(ctypes.c_uint32(DDS_LC_FATAL | DDS_LC_ERROR))
        _quiet = True


def participant(domain: int) -> DomainParticipant:
    """A participant on `domain` (0..232), on loopback unless CYCLONEDDS_URI is set."""
    if not 0 <= domain <= MAX_DOMAIN_ID:
        raise ValueError(f"DDS domain {domain} is outside 0..{MAX_DOMAIN_ID}")
    _quiet_warnings()
    if "CYCLONEDDS_URI" not in os.environ and domain not in _domains:
        _domains[domain] = Domain(domain, LOOPBACK_CONFIG)
    dp = DomainParticipant(domain)
    _users[domain] = _users.get(domain, 0) + 1
    return dp


def delete_participant(dp: DomainParticipant) -> None:
    """Delete `dp` with every entity it made and, when it was the last of `participant`'s on
    its domain, the domain configured for it: now, in that order, while the interpreter is
    whole. Left to interpreter shutdown, whose finalizers run in no set order, Cyclone's
    dds_delete sometimes never returned: `companion doctor --fc dds` printed its report and
    hung in `Entity.__del__` (about 1 run in 15; none in 112 with this). The binding deletes
    through `__del__` (it has no other call); the children's own finalizers then find their
    handles gone, which Cyclone answers with an error code."""
    if getattr(dp, "_deleted_here", False):
        return  # (a second close)
    domain = dp.get_domain_id()
    dp.__del__()
    dp._deleted_here = True
    _users[domain] = _users.get(domain, 1) - 1
    if _users[domain] <= 0 and domain in _domains:
        _domains.pop(domain).__del__()


class Inbox:
    """Readers whose samples are taken, in one pass over the readers, on the consumer's thread.

    `subscribe(topic, type, handler)` adds a reader; `drain()` takes what every reader holds
    and calls `handler(sample, arrival)` for each (arrival: Unix s of the take), on the
    caller's thread; `wait(timeout)` blocks until a sample is waiting. `fileno()` becomes readable when samples are waiting: a watcher thread
    blocks in Cyclone's WaitSet (in C, without the GIL) and writes a byte to a pipe, then
    waits for the next drain. No Python runs on Cyclone's threads: a listener callback
    would need the GIL, and a consumer busy-polling on it would hold that up to Python's
    5 ms switch interval on every sample. A sample that does not deserialize (garbage, or
    another layout under the type name) is counted in `undecodable` and dropped."""

    def __init__(self, dp: DomainParticipant) -> None:
        self._dp = dp
        self._readers: list[tuple[DataReader, type, Callable[[object, float], None]]] = []
        self._waitset = WaitSet(dp)  # the watcher thread's
        self._direct = WaitSet(dp)  # the consumer's own (`wait`)
        self._r, self._w = os.pipe()
        os.set_blocking(self._r, False)
        self._drained = threading.Event()
        self._closing = False
        self._watcher: threading.Thread | None = None
        self.undecodable = 0

    def subscribe(self, topic: str, cls: type, handler: Callable[[object, float], None], qos: Qos = QOS,
                  wakes: bool = True) -> DataReader:
        """A reader of `topic`; `wakes`: its samples end a `wait` (others are only drained along)."""
        reader = DataReader(self._dp, Topic(self._dp, topic, cls, qos=qos), qos=qos)
        for ws in (self._waitset, self._direct) if wakes else (self._waitset,):
            ws.attach(ReadCondition(reader, SampleState.Any | ViewState.Any | InstanceState.Any))
        self._readers.append((reader, cls, handler))
        return reader

    def fileno(self) -> int:
        """Readable when samples are waiting (starts the watcher thread on first use)."""
        if self._watcher is None:
            self._drained.set()
            self._watcher = threading.Thread(target=self._watch, name="dds-inbox", daemon=True)
            self._watcher.start()
        return self._r

    def _watch(self) -> None:
        while not self._closing:
            self._drained.wait()
            if self._closing:
                return
            if self._waitset.wait(WATCH_TIMEOUT_NS) > 0 and not self._closing:
                self._drained.clear()
                os.write(self._w, b"x")

    def wait(self, timeout_s: float) -> bool:
        """Block (in C, without the GIL) until a sample of a waking reader is waiting or
        `timeout_s` passes; True if one is. The low-latency way for a consumer that would otherwise spin: Cyclone's
        receive thread, not the consumer, needs the core when a sample comes in."""
        return self._direct.wait(max(0, round(timeout_s * 1e9))) > 0

    def drain(self) -> int:
        """Hand every waiting sample to its handler; the number handled."""
        try:
            os.read(self._r, 4096)
        except BlockingIOError:
            pass
        handled = 0
        for reader, cls, handler in self._readers:
            got = self._take(reader, cls)
            if got:
                now = time.time()
                for sample in got:
                    handler(sample, now)
                handled += len(got)
        self._drained.set()
        return handled

    def _take(self, reader: DataReader, cls: type) -> list:
        """Up to MAX_TAKE_SAMPLES samples of `reader`, one `take` each: the binding deserializes
        a whole batch and raises on its first bad sample, so a batch would lose the good
        samples beside a bad one. A sample that does not deserialize is counted and dropped."""
        out = []
        for _ in range(MAX_TAKE_SAMPLES):
            try:
                batch = reader.take(N=1)
            except DDSException:
                raise  # the reader itself failed, not a sample
            except Exception:  # the binding's deserialization of this sample failed
                self.undecodable += 1
                continue
            if not batch:
                break
            if isinstance(batch[0], cls):  # a writer that leaves delivers an invalid sample: state only
                out.append(batch[0])
        return out

    def close(self) -> None:
        self._closing = True
        self._drained.set()
        if self._watcher is not None:
            self._watcher.join(timeout=2 * WATCH_TIMEOUT_NS / 1e9)
        os.close(self._r)
        os.close(self._w)
