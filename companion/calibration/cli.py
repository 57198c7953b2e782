"""`companion calibrate`: fit vehicle-file parameters from test-stand and pendulum measurements.

    companion calibrate inertia      pendulum.csv            [--vehicle V.toml (--write | -o NEW.toml)] [--png DIR]
    companion calibrate esc-map      pwm_speed.csv...        [--unidirectional] ...
    companion calibrate thrust       speed_force.csv...      [--unidirectional] ...
    companion calibrate esc-dynamics steps.csv reversal.csv... [--no-delay] ...

Each prints the fitted values with standard errors and 95 % confidence intervals, the fit
quality (RMS residual, R^2, outliers rejected), writes PNG plots with --png DIR and, with
--vehicle FILE, shows the change to the vehicle file; --write updates FILE in place, -o writes
a new file. The result is validated (it must load with companion.config.vehicle.parse_vehicle)
before anything is written. Bad input or a fit failing its quality check is one line on
stderr and a non-zero exit (2: bad input, 3: quality check), with no vehicle file written.
File formats and procedures: docs/calibration.md.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from companion.calibration import CalibrationError, FitQualityError
from companion.calibration import esc_dynamics, esc_map_fit, pendulum, thrust_fit
from companion.calibration.measurements import Measurements, read_csv, require_increasing
from companion.calibration.robust import DEFAULT_K, Fit, Quality, check_fit, check_rel_se, t_factor
from companion.calibration.vehicle_update import (
    effective_value, format_value, get_value, parse_document, read_text, updated_text, validate_text,
    write_updated_vehicle,
)
from companion.config.validated_toml import ConfigError, resolve_named_file
from companion.config.vehicle import VEHICLE_DIR, Vehicle, load_vehicle

EXIT_BAD_INPUT = 2
EXIT_QUALITY = 3


# -- arguments -------------------------------------------------------------------------------------

def add_arguments(parser: argparse.ArgumentParser) -> None:
    common = argparse.ArgumentParser(add_help=False)
    g = common.add_argument_group("vehicle file")
    g.add_argument("--vehicle", metavar="FILE", help="vehicle file (or shipped name) to update; also gives "
                   "esc.reversible and the PWM limits")
    out = g.add_mutually_exclusive_group()
    out.add_argument("--write", action="store_true", help="update the --vehicle file in place")
    out.add_argument("-o", "--output", metavar="NEW.toml", type=Path, help="write the updated vehicle to a new file")
    g.add_argument("--png", metavar="DIR", type=Path, help="write plots (data, fit, residuals) as PNG into DIR")
    f = common.add_argument_group("fit")
    f.add_argument("--reject-k", type=float, default=DEFAULT_K, metavar="K",
                   help=f"reject samples beyond K robust standard deviations (1.4826 MAD) (default {DEFAULT_K:g})")
    f.add_argument("--min-r2", type=float, default=Quality.min_r_squared, metavar="R2",
                   help=f"refuse fits with R^2 below this (default {Quality.min_r_squared:g})")
    f.add_argument("--max-rel-se", type=float, default=Quality.max_rel_se, metavar="FRAC",
                   help=f"refuse values with a larger relative standard error (default {Quality.max_rel_se:g})")
    f.add_argument("--max-rejected", type=float, default=Quality.max_rejected_fraction, metavar="FRAC",
                   help=f"refuse fits rejecting a larger fraction of the samples (default {Quality.max_rejected_fraction:g})")

    sub = parser.add_subparsers(dest="measurement", metavar="MEASUREMENT")
    sub.required = True
    p = sub.add_parser("inertia", parents=[common], help="moments of inertia from a bifilar pendulum (A.1)",
                       description="J = m g r^2 tau^2 / (4 pi^2 L) per axis (A.1); writes body.inertia_kg_m2")
    p.add_argument("setup", type=Path, help="CSV: axis,mass_kg,cable_length_m,radius_m,period_s and/or trace_file")
    p.set_defaults(_calibrate=run_inertia)

    p = sub.add_parser("esc-map", parents=[common], help="PWM against rotor speed per direction (A.15)",
                       description="PWM = a w^2 + b w + c per direction (A.15); writes esc.map_fwd and esc.map_rev")
    p.add_argument("files", nargs="+", type=Path, help="CSV: pwm_us,speed_rad_s (speed signed: < 0 in reverse)")
    _direction_options(p)
    p.add_argument("--pwm-min", type=float, metavar="US", help="lower PWM limit (default: the vehicle's, else 1000)")
    p.add_argument("--pwm-max", type=float, metavar="US", help="upper PWM limit (default: the vehicle's, else 2000)")
    p.set_defaults(_calibrate=run_esc_map)

    p = sub.add_parser("thrust", parents=[common], help="thrust coefficients c+, c- (A.16) and drag ratio b",
                       description="f = c+ w^2 / -c- w^2 (A.16), torque = b f; writes rotors.thrust_coeff_fwd/_rev "
                                   "and rotors.drag_ratio_m")
    p.add_argument("files", nargs="+", type=Path, help="CSV: speed_rad_s,force_n[,torque_n_m]")
    _direction_options(p)
    p.set_defaults(_calibrate=run_thrust)

    p = sub.add_parser("esc-dynamics", parents=[common], help="ESC time constant (A.10) and reversal time",
                       description="tau_m from step responses (A.10) and the reversal time (reverse command at "
                                   "hover speed -> 90 %% of the final reverse speed); writes esc.time_constant_s "
                                   "and esc.reversal_time_s")
    p.add_argument("files", nargs="+", type=Path, help="CSV: time_s,command_rad_s|pwm_us,speed_rad_s")
    p.add_argument("--no-delay", action="store_true", help="fit the pure first-order model only (no transport delay)")
    p.add_argument("--stall-speed", type=float, default=5.0, metavar="RAD_S",
                   help="|speed| at or below this counts as stopped (default 5)")
    p.set_defaults(_calibrate=run_esc_dynamics)


def _direction_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--unidirectional", action="store_true",
                   help="fit the forward direction only (implied by esc.reversible = false)")
    p.add_argument("--stall-speed", type=float, default=5.0, metavar="RAD_S",
                   help="|speed| at or below this counts as stopped: not part of either direction (default 5)")


def main(args: argparse.Namespace) -> int:
    name = getattr(args, "measurement", None) or "calibrate"
    try:
        _check_options(args)
        return int(args._calibrate(args) or 0)
    except FitQualityError as exc:
        print(f"companion calibrate {name}: {exc}", file=sys.stderr)
        return EXIT_QUALITY
    except ConfigError as exc:  # CalibrationError is one
        print(f"companion calibrate {name}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f"companion calibrate {name}: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


def _check_options(args: argparse.Namespace) -> None:
    if (args.write or args.output) and not args.vehicle:
        raise CalibrationError("--write and -o need --vehicle FILE (the vehicle file to update)")
    if args.reject_k <= 1.0:
        raise CalibrationError(f"--reject-k must be > 1, got {args.reject_k:g}")
    if not 0.0 < args.max_rel_se:
        raise CalibrationError(f"--max-rel-se must be > 0, got {args.max_rel_se:g}")


def _quality(args: argparse.Namespace) -> Quality:
    return Quality(args.min_r2, args.max_rel_se, args.max_rejected)


# -- the vehicle file ------------------------------------------------------------------------------

@dataclass
class VehicleContext:
    path: Path
    shipped: bool
    text: str
    doc: Any
    vehicle: Vehicle | None  # None when the file does not load as it is (it must after the update)
    load_error: str

    def get(self, key: str) -> Any:
        """The file's own value at a dotted key (None when absent: maybe inherited)."""
        return get_value(self.doc, key)

    @property
    def reversible(self) -> bool:
        if self.vehicle is not None:  # own or inherited (extends)
            return self.vehicle.esc.reversible
        value = self.get("esc.reversible")
        if value is None:
            raise CalibrationError(f"{self.path}: esc.reversible: missing ({self.load_error})")
        if not isinstance(value, bool):
            raise CalibrationError(f"{self.path}: esc.reversible: expected true or false, got {value!r}")
        return value

    def pwm_limits(self) -> tuple[float, float]:
        if self.vehicle is not None:
            return self.vehicle.esc.pwm_min_us, self.vehicle.esc.pwm_max_us
        lo, hi = self.get("esc.pwm_min_us"), self.get("esc.pwm_max_us")
        ok = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)  # noqa: E731
        return (float(lo) if ok(lo) else 1000.0), (float(hi) if ok(hi) else 2000.0)

    def old_value(self, key: str) -> str:
        own = self.get(key)
        if own is not None:
            return _toml_text(own)
        inherited = effective_value(self.vehicle, key) if self.vehicle is not None else None
        return f"(inherited {_toml_text(inherited)})" if inherited is not None else "(absent)"


def _vehicle(args: argparse.Namespace) -> VehicleContext | None:
    if not args.vehicle:
        return None
    path = resolve_named_file(args.vehicle, VEHICLE_DIR, "vehicle")
    shipped = path.resolve().parent == VEHICLE_DIR.resolve() and not Path(args.vehicle).exists()
    if args.write and shipped:
        raise CalibrationError(f"--write would edit the shipped vehicle '{args.vehicle}'; "
                               f"use -o NEW.toml (or --vehicle {path} --write if you mean it)")
    text = read_text(path)
    doc = parse_document(text, str(path))
    try:
        vehicle, err = load_vehicle(path), ""
    except ConfigError as exc:
        vehicle, err = None, str(exc)
    return VehicleContext(path, shipped, text, doc, vehicle, err)


def finish(args: argparse.Namespace, ctx: VehicleContext | None, updates: Mapping[str, Any]) -> Vehicle | None:
    """Show the vehicle-file change and write it (--write / -o) once it validates."""
    if ctx is None:
        if updates:
            print("\n(no --vehicle: nothing written)")
        return None
    if not updates:
        print(f"\n{ctx.path}: nothing to update")
        return None
    new_text = updated_text(ctx.text, updates, str(ctx.path), ctx.vehicle)
    dest = ctx.path if args.write else args.output
    try:
        vehicle = validate_text(new_text, dest or ctx.path)
    except ConfigError as exc:
        raise CalibrationError(f"not writing {dest or ctx.path}: the updated vehicle file would not load: {exc}") from None
    print(f"\nvehicle file {ctx.path}:")
    new_doc = parse_document(new_text, str(ctx.path))
    for key in updates:
        print(f"  {key}: {ctx.old_value(key)} -> {_toml_text(get_value(new_doc, key))}")
    if ctx.vehicle is None:
        print(f"  (the file did not load before the update: {ctx.load_error}; it does now)")
    if dest is None:
        print("  dry run: --write updates the file in place, -o NEW.toml writes a copy")
        return vehicle
    vehicle = write_updated_vehicle(ctx.path, updates, dest)
    print(f"wrote {dest} (loads and validates)")
    return vehicle


def _toml_text(value: Any) -> str:
    try:
        return format_value(value)
    except (TypeError, ValueError, CalibrationError):
        return repr(value)


def _reversible(args: argparse.Namespace, ctx: VehicleContext | None) -> tuple[bool, str]:
    """Are both directions required? And why (for messages)."""
    if args.unidirectional:
        return False, "--unidirectional"
    if ctx is not None and not ctx.reversible:
        return False, f"esc.reversible = false in {ctx.path}"
    return True, (f"esc.reversible = true in {ctx.path}" if ctx else "both directions by default")


def _refuse_reverse(n_reverse: int, why: str, ctx: VehicleContext | None) -> None:
    if n_reverse and ctx is not None and why.startswith("esc.reversible = false"):
        raise CalibrationError(f"{n_reverse} reverse samples (speed < 0), but {why}: pass --unidirectional to fit "
                               f"the forward direction only, or set esc.reversible = true")


# -- printing --------------------------------------------------------------------------------------

def _num(x: float, digits: int = 5) -> str:
    return f"{x:.{digits}g}" if math.isfinite(x) else "nan"


def value_line(label: str, value: float, se: float, unit: str, dof: int | None, digits: int = 5) -> str:
    """'c+ = 1.8184e-05 N s^2  +- 9.5e-09 (0.05 %)  95 % CI [1.8165e-05, 1.8203e-05]'."""
    rel = f" ({100 * abs(se / value):.2g} %)" if value and math.isfinite(se) else ""
    s = f"  {label} = {_num(value, digits)} {unit}  +- {_num(se, 2)}{rel}"
    if dof is not None and math.isfinite(se):
        h = t_factor(dof) * se
        s += f"  95 % CI [{_num(value - h, digits)}, {_num(value + h, digits)}]"
    return s


def quality_line(fit: Fit, unit: str) -> str:
    return (f"  fit: {fit.n_used} of {fit.n} samples, RMS residual {_num(fit.rms, 3)} {unit}, "
            f"R^2 {fit.r_squared:.5f}, {fit.n_rejected} rejected as outliers")


def _plot(args: argparse.Namespace, name: str, draw: Callable[[Any, Path], Path]) -> None:
    """draw(plots_module, path) when --png DIR was given (matplotlib is imported only then)."""
    if args.png is None:
        return
    from companion.calibration import plots

    try:
        path = draw(plots, args.png / name)
    except OSError as exc:
        raise CalibrationError(f"cannot write the plot {args.png / name}: {exc.strerror or exc}") from None
    print(f"  plot: {path}")


def _read_many(files: list[Path], required, optional=(), min_rows: int = 1) -> list[Measurements]:
    return [read_csv(f, required, optional, min_rows=min_rows) for f in files]


# -- inertia ---------------------------------------------------------------------------------------

def run_inertia(args: argparse.Namespace) -> int:
    quality = _quality(args)
    ctx = _vehicle(args)
    m = read_csv(args.setup, ["axis", "mass_kg", "cable_length_m", "radius_m"],
                 ["period_s", "trace_file", "cable_length_sd_m", "radius_sd_m"],
                 allow_empty=["period_s", "trace_file"])
    if not (m.has("period_s") or m.has("trace_file")):
        raise CalibrationError(f"{m.path}: missing column for the swing period: period_s (or period_ms) "
                               f"or trace_file (a time/angle or time/rate CSV per row)")
    by_axis: dict[str, list[pendulum.PendulumMeasurement]] = {}
    traces: list[tuple[str, int, pendulum.OscillationFit]] = []
    checks: list[Callable[[], None]] = []
    for i in range(len(m)):
        axis = m["axis"][i].strip().lower()
        if axis not in pendulum.AXES:
            raise m.error(f"axis must be x, y or z, got '{m['axis'][i]}'", i, "axis")
        geom = {}
        for key in ("mass_kg", "cable_length_m", "radius_m"):
            v = float(m[key][i])
            if v <= 0:
                raise m.error(f"must be > 0, got {v:g}", i, key)
            geom[key] = v
        for key in ("cable_length_sd_m", "radius_sd_m"):
            if m.has(key):
                v = float(m[key][i])
                if v < 0:
                    raise m.error(f"must be >= 0, got {v:g}", i, key)
                geom[key] = v
        period = float(m["period_s"][i]) if m.has("period_s") else math.nan
        trace = m["trace_file"][i] if m.has("trace_file") else ""
        if math.isfinite(period) == bool(trace):
            raise m.error("give either period_s or trace_file (exactly one)", i)
        where = m.where(i)
        if trace:
            tpath = Path(trace)
            tpath = tpath if tpath.is_absolute() else m.path.parent / tpath
            try:
                tm = read_csv(tpath, ["time_s", ("angle_rad", "rate_rad_s")], min_rows=20)
            except CalibrationError as exc:
                raise CalibrationError(f"{where}: trace_file: {exc}") from None
            require_increasing(tm)
            x = tm["angle_rad"] if tm.has("angle_rad") else tm["rate_rad_s"]
            osc = pendulum.fit_oscillation(tm["time_s"], x, k=args.reject_k, subject=str(tpath))
            checks.append(lambda osc=osc, tpath=tpath: check_fit(osc.fit, quality, f"{tpath}: swing fit"))
            pm = pendulum.PendulumMeasurement(axis, period_s=osc.period_s, period_se=osc.period_se, where=where,
                                              trace=osc, **geom)
            traces.append((axis, sum(1 for a, _, _ in traces if a == axis) + 1, osc))
        else:
            if period <= 0:
                raise m.error(f"must be > 0, got {period:g}", i, "period_s")
            pm = pendulum.PendulumMeasurement(axis, period_s=period, where=where, **geom)
        by_axis.setdefault(axis, []).append(pm)

    results = {axis: pendulum.axis_inertia(axis, by_axis[axis], k=args.reject_k) for axis in pendulum.AXES if axis in by_axis}
    print(f"inertia: {m.path}: {len(m)} measurements, bifilar pendulum J = m g r^2 tau^2 / (4 pi^2 L) (A.1)")
    for axis, res in results.items():
        print(f"\naxis {axis}: {len(res.measurements)} measurement(s), {res.n_rejected} rejected as outliers")
        for pm, bad in zip(res.measurements, res.location.rejected):
            src = f"trace: period {pm.period_s:.5f} s +- {pm.period_se:.2g} (damped {pm.trace.damped_period_s:.5f} s, " \
                  f"zero crossings {pm.trace.crossing_period_s:.5f} s, R^2 {pm.trace.fit.r_squared:.4f}, " \
                  f"{pm.trace.fit.n_rejected} samples rejected)" if pm.trace else f"period {pm.period_s:.5f} s"
            print(f"    {pm.where.split(': ')[-1]}: {src} -> J {pm.inertia:.5g}{'  REJECTED' if bad else ''}")
        dof = max(res.location.n_used - 1, 1) if res.location.n_used > 1 else (res.measurements[0].trace.fit.dof
                                                                                 if res.measurements[0].trace else None)
        print(value_line(f"J{axis}", res.inertia, res.se, "kg m^2", dof))
    _plot(args, "inertia.png", lambda plots, p: plots.plot_inertia(list(results.values()), p))
    for axis, n, osc in traces:
        _plot(args, f"inertia-trace-{axis}-{n}.png",
              lambda plots, p, osc=osc, axis=axis: plots.plot_oscillation(osc, p, f"Bifilar pendulum, axis {axis}"))
    for check in checks:
        check()
    for axis, res in results.items():
        check_rel_se(res.inertia, res.se, quality, f"{m.path}: axis {axis} inertia")
    missing = [a for a in pendulum.AXES if a not in results]
    if missing and ctx is not None:
        print(f"\nnot measured: axis {', '.join(missing)} (kept from the vehicle file)")
    finish(args, ctx, {"body.inertia_kg_m2": [results[a].inertia if a in results else None for a in pendulum.AXES]})
    return 0


# -- esc-map ---------------------------------------------------------------------------------------

def run_esc_map(args: argparse.Namespace) -> int:
    quality = _quality(args)
    ctx = _vehicle(args)
    reversible, why = _reversible(args, ctx)
    lo, hi = ctx.pwm_limits() if ctx else (1000.0, 2000.0)
    pwm_min = args.pwm_min if args.pwm_min is not None else lo
    pwm_max = args.pwm_max if args.pwm_max is not None else hi
    if pwm_max <= pwm_min:
        raise CalibrationError(f"PWM limits: max {pwm_max:g} us must exceed min {pwm_min:g} us")
    ms = _read_many(args.files, ["pwm_us", "speed_rad_s"])
    pwm = np.concatenate([m["pwm_us"] for m in ms])
    speed = np.concatenate([m["speed_rad_s"] for m in ms])
    subject = ", ".join(str(m.path) for m in ms)
    _refuse_reverse(int(np.count_nonzero(speed < -args.stall_speed)), why, ctx)
    res = esc_map_fit.fit_esc_map(pwm, speed, reversible=reversible, pwm_min=pwm_min, pwm_max=pwm_max,
                                  stall_speed=args.stall_speed, k=args.reject_k, subject=subject)
    print(f"esc-map: {subject}: {res.n_samples} samples; PWM = a w^2 + b w + c per direction (A.15); "
          f"{'both directions' if reversible else 'forward only'} ({why})")
    if res.n_outside:
        print(f"  {res.n_outside} samples outside [{pwm_min:g}, {pwm_max:g}] us ignored")
    if res.n_reverse_ignored:
        print(f"  {res.n_reverse_ignored} reverse samples ignored (forward only)")
    print(f"  {res.n_stopped} samples stopped (|w| <= {args.stall_speed:g} rad/s) in the dead band / below the start pulse: not fitted")
    for b in (res.fwd, res.rev):
        if b is None:
            continue
        print(f"\n{b.name} (map_{'fwd' if b.forward else 'rev'}), residuals in rotor speed:")
        for name, unit in (("a", "us s^2/rad^2"), ("b", "us s/rad"), ("c", "us")):
            print(value_line(name, b.fit.value(name), b.fit.se(name), unit, b.fit.dof))
        print(quality_line(b.fit, "rad/s") + (f" ({b.n_dropouts} stopped at speed: drop-outs)" if b.n_dropouts else ""))
        last_stop, first_turn = b.observed_start
        print(f"  start pulse c = {b.coeffs[2]:.1f} us; observed: "
              + (f"stopped at {last_stop:.0f} us, " if math.isfinite(last_stop) else "")
              + f"turning {b.name} at {first_turn:.0f} us")
        print(value_line(f"speed at {b.limit_pwm:g} us", b.speed_at_limit, b.speed_at_limit_se, "rad/s", b.fit.dof, 4))
    if res.dead_band is not None:
        lo, hi = res.dead_band
        print(f"\ndead band: {lo:.1f} .. {hi:.1f} us ({hi - lo:.1f} us wide)")
    _plot(args, "esc-map.png", lambda plots, p: plots.plot_esc_map(res, p, pwm, speed))
    for b in (res.fwd, res.rev):
        if b is not None:
            check_fit(b.fit, quality, f"{subject}: {b.name} branch", value=b.speed_at_limit, se=b.speed_at_limit_se)
    updates = res.vehicle_updates()
    if ctx is not None and res.rev is None and ctx.reversible:
        print("\nforward only (--unidirectional): esc.map_rev kept from the vehicle file")
    finish(args, ctx, updates)
    return 0


# -- thrust ----------------------------------------------------------------------------------------

def run_thrust(args: argparse.Namespace) -> int:
    quality = _quality(args)
    ctx = _vehicle(args)
    reversible, why = _reversible(args, ctx)
    ms = _read_many(args.files, ["speed_rad_s", "force_n"], ["torque_n_m"])
    with_torque = [m.has("torque_n_m") for m in ms]
    if any(with_torque) and not all(with_torque):
        missing = next(m for m in ms if not m.has("torque_n_m"))
        raise CalibrationError(f"{missing.path}: missing column torque_n_m (the other files have it; give it "
                               f"in all or none)")
    speed = np.concatenate([m["speed_rad_s"] for m in ms])
    force = np.concatenate([m["force_n"] for m in ms])
    torque = np.concatenate([m["torque_n_m"] for m in ms]) if all(with_torque) else None
    subject = ", ".join(str(m.path) for m in ms)
    _refuse_reverse(int(np.count_nonzero(speed < -args.stall_speed)), why, ctx)
    res = thrust_fit.fit_thrust(speed, force, torque, reversible=reversible, stall_speed=args.stall_speed,
                                k=args.reject_k, subject=subject)
    print(f"thrust: {subject}: {res.n_samples} samples; f = c+ w^2 (w >= 0), f = -c- w^2 (w < 0) (A.16); "
          f"{'both directions' if reversible else 'forward only'} ({why})")
    if res.n_stopped:
        print(f"  {res.n_stopped} samples stopped (|w| <= {args.stall_speed:g} rad/s): not fitted")
    if res.n_reverse_ignored:
        print(f"  {res.n_reverse_ignored} reverse samples ignored (forward only)")
    for d in (res.fwd, res.rev):
        if d is None:
            continue
        label = "c+" if d.forward else "c-"
        print(f"\n{'forward' if d.forward else 'reverse'} ({label}):")
        print(value_line(label, d.coeff, d.coeff_se, "N s^2", d.fit.dof))
        print(quality_line(d.fit, "N"))
    if res.rev is not None:
        print(f"\n  c- / c+ = {res.rev.coeff / res.fwd.coeff:.4f}")
    if res.drag is not None:
        dr = res.drag
        print("\ndrag ratio (yaw torque = b f):")
        print(value_line("b", dr.ratio, dr.ratio_se, "m", dr.fit.dof))
        print(quality_line(dr.fit, "N m") + ("; torque opposes the force sign (the rotor spins the other way): "
                                              "|b| written" if dr.fit.value("b") < 0 else ""))
    _plot(args, "thrust.png", lambda plots, p: plots.plot_thrust(res, p))
    for d in (res.fwd, res.rev):
        if d is not None:
            check_fit(d.fit, quality, f"{subject}: {'forward' if d.forward else 'reverse'} thrust", key="c")
    if res.drag is not None:
        check_fit(res.drag.fit, quality, f"{subject}: drag ratio", key="b")
    finish(args, ctx, res.vehicle_updates())
    return 0


# -- esc-dynamics ----------------------------------------------------------------------------------

def run_esc_dynamics(args: argparse.Namespace) -> int:
    quality = _quality(args)
    ctx = _vehicle(args)
    ms = _read_many(args.files, ["time_s", ("command_rad_s", "pwm_us"), "speed_rad_s"], min_rows=2)
    steps: list[esc_dynamics.Step] = []
    for m in ms:
        require_increasing(m)
        command = m["command_rad_s"] if m.has("command_rad_s") else m["pwm_us"]
        found = esc_dynamics.find_steps(m["time_s"], command, m["speed_rad_s"], stall_speed=args.stall_speed,
                                        source=str(m.path), lines=m.lines, signed_command=m.has("command_rad_s"))
        if not found:
            raise CalibrationError(f"{m.path}: the command never changes: no step to fit (column {m.headers.get('command_rad_s') or m.headers['pwm_us']})")
        steps += found
    kinds = {k: [s for s in steps if s.kind == k] for k in ("step", "reversal", "unreversal", "start-stop", "short")}
    subject = ", ".join(str(m.path) for m in ms)
    print(f"esc-dynamics: {subject}: {len(steps)} command changes: {len(kinds['step'])} same-direction steps, "
          f"{len(kinds['reversal'])} forward-to-reverse, {len(kinds['unreversal'])} reverse-to-forward, "
          f"{len(kinds['start-stop'])} from/to standstill (not used), {len(kinds['short'])} too short (not used)")
    if not kinds["step"] and not kinds["reversal"]:
        raise CalibrationError(f"{subject}: no usable step: need steps between two turning speeds "
                               f"(same direction, for tau_m) or forward-to-reverse commands (reversal time)")
    updates: dict[str, float] = {}
    checks: list[Callable[[], None]] = []
    tc = None
    if kinds["step"]:
        tc = esc_dynamics.fit_time_constant(kinds["step"], allow_delay=not args.no_delay, k=args.reject_k, subject=subject)
        print("\ntime constant, tau_m w' = w_des - w (A.10), all steps fitted together:")
        w0 = tc.without_delay
        print(f"  first order:            tau_m = {w0.tau * 1e3:.2f} ms +- {w0.tau_se * 1e3:.2g} ms, "
              f"RMS {w0.fit.rms:.3g} rad/s, R^2 {w0.fit.r_squared:.5f}, {w0.fit.n_rejected} of {w0.fit.n} rejected")
        if tc.with_delay is not None:
            wd = tc.with_delay
            print(f"  first order with delay: tau_m = {wd.tau * 1e3:.2f} ms +- {wd.tau_se * 1e3:.2g} ms, "
                  f"delay {wd.delay_s * 1e3:.2f} ms +- {wd.delay_se * 1e3:.2g} ms, RMS {wd.fit.rms:.3g} rad/s, "
                  f"R^2 {wd.fit.r_squared:.5f}; F-test p = {tc.p_value:.3g}: "
                  f"{'the delay improves the fit significantly' if tc.delay_significant else 'no significant improvement'}")
        chosen = tc.chosen
        print(f"  chosen: {'with' if chosen.delay else 'without'} delay")
        print(value_line("tau_m", chosen.tau, chosen.tau_se, "s", chosen.fit.dof, 4))
        if chosen.delay:
            print(f"  (the vehicle file has no delay field: the {chosen.delay_s * 1e3:.1f} ms delay is not written; "
                  f"--no-delay writes the pure first-order fit {w0.tau:.4g} s instead)")
        for s, (tau, se) in zip(chosen.steps, tc.per_step_tau):
            print(f"    {s.source}: {s.w_before:.0f} -> {s.w_after:.0f} rad/s: tau {tau * 1e3:.1f} ms +- {se * 1e3:.2g}")
        updates["esc.time_constant_s"] = chosen.tau
        checks.append(lambda: check_fit(chosen.fit, quality, f"{subject}: time constant", key="tau_s"))
    rev_result = None
    if kinds["reversal"]:
        revs = [esc_dynamics.reversal_timing(s, stall_speed=args.stall_speed, k=args.reject_k) for s in kinds["reversal"]]
        t_rev, se, loc = esc_dynamics.combine_reversals(revs, k=args.reject_k)
        rev_result = revs
        print("\nreversal time: reverse command -> 90 % of the final reverse speed:")
        for r, bad in zip(revs, loc.rejected):
            print(f"    {r.step.source}: {r.step.w_before:.0f} -> {r.w_final:.0f} rad/s: {r.time_s:.4f} s +- {r.se:.2g} "
                  f"(stopped after {r.stop_s:.3f} s, turning backwards after {r.restart_s:.3f} s)"
                  f"{'  REJECTED' if bad else ''}")
        print(value_line("reversal time", t_rev, se, "s", max(loc.n_used - 1, 1) if loc.n_used > 1 else None, 4))
        if ctx is not None and ctx.vehicle is not None:
            hover = ctx.vehicle.hover_speed_rad_s
            start = float(np.median([r.step.w_before for r in revs]))
            if abs(start - hover) > 0.2 * hover:
                print(f"  note: reversed from {start:.0f} rad/s; the vehicle hovers at {hover:.0f} rad/s "
                      f"(the definition is from hover speed)")
        if ctx is not None and not ctx.reversible:
            print(f"  esc.reversible = false in {ctx.path}: the reversal time is not written")
        else:
            updates["esc.reversal_time_s"] = t_rev
        checks.append(lambda: check_rel_se(t_rev, se, quality, f"{subject}: reversal time"))
    elif ctx is not None and ctx.reversible:
        print("\nno forward-to-reverse command in the data: esc.reversal_time_s kept")
    if kinds["unreversal"]:
        backs = [esc_dynamics.reversal_timing(s, stall_speed=args.stall_speed, k=args.reject_k) for s in kinds["unreversal"]]
        print("  reverse to forward (not written): " + ", ".join(f"{b.time_s:.4f} s" for b in backs))
    if tc is not None:
        _plot(args, "esc-steps.png", lambda plots, p: plots.plot_steps(tc, p))
    if rev_result:
        _plot(args, "esc-reversal.png", lambda plots, p: plots.plot_reversals(rev_result, p))
    for check in checks:
        check()
    finish(args, ctx, updates)
    return 0
