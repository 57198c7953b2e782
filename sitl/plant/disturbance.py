"""The scenario's disturbances as the plant evaluates them (`[disturbance]` of a scenario,
`sitl.scenario.Disturbance`; docs/files.md): per axis a constant plus sinusoids."""

from __future__ import annotations

import math

import numpy as np

from companion._kernels.jit import kernel


@kernel
def disturbance_sum(t: float, amp: np.ndarray, freq: np.ndarray, phase: np.ndarray, const: np.ndarray,
                    out: np.ndarray) -> None:
    """`out[a] = const[a] + sum_k amp[k, a] sin(freq[k, a] t + phase[k, a])`: the one
    definition of a scenario's disturbance, evaluated by the plant (`sitl.plant.dynamics`)
    for its integration and for the `/truth` it logs."""
    for a in range(3):
        acc = const[a]
        for k in range(amp.shape[0]):
            acc += amp[k, a] * math.sin(freq[k, a] * t + phase[k, a])
        out[a] = acc
