"""``idmpc signal KIND --length N [--power P] [--band LO HI] [--seed S] --out FILE``, and
``idmpc signal design --from result.json --out FILE``: exactly the signal the design validated."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from idmpc import signals
from idmpc._output import check_output_file
from idmpc.design import load_design_spectrum
from idmpc.design.realization import reproduce_signal, signal_digest, validated_signal
from idmpc.errors import InputError
from idmpc.io import SIGNAL_SUFFIXES, to_jsonable, write_signal
from idmpc.scenario.resources import check_memory
from idmpc.signals import Signal
from idmpc.signals.multichannel import COMBINATIONS, multichannel_signal


def make_signal(args):
    """The signal ``args`` ask for (a :class:`~idmpc.signals.Signal`)."""
    if args.kind == "design":
        return _design_signal(args)
    _check_request(args)
    return _generated(args)


def _check_request(args) -> None:
    """The checks every generated signal (one channel or several) passes first."""
    if args.length is None:
        raise InputError(f"KIND {args.kind!r} needs --length N (the number of samples)", field="--length")
    _check_common(args)
    if args.length < 1:
        raise InputError(f"--length must be ≥ 1, got {args.length}", field="--length")
    channels = getattr(args, "channels", 1)       # identify's --power signals have one channel
    check_memory(args.length * channels * 8 * 6, f"a signal of --length {args.length}"
                 + (f" × {channels} channels" if channels > 1 else ""), "--length",
                 getattr(args, "max_memory", None))
    if not (math.isfinite(args.power) and args.power > 0):
        raise InputError(f"--power must be > 0 and finite, got {args.power}", field="--power")
    if args.period is not None:
        if args.kind != "multisine":
            raise InputError(f"--period applies to multisine (and design) signals, not {args.kind}; "
                             "drop it", field="--period")
        if not 2 <= args.period <= args.length:
            raise InputError(f"--period must lie in [2, --length = {args.length}], got {args.period}",
                             field="--period")
    if args.band is not None:
        lo, hi = args.band
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi <= 1):
            raise InputError(f"--band must be LO HI with 0 ≤ LO < HI ≤ 1 (fractions of Nyquist), got "
                             f"{lo} {hi}", field="--band")
        if args.kind == "white":
            raise InputError("--band does not apply to white noise; use 'rbs' or 'multisine'", field="--band")
        if args.kind == "prbs" and lo != 0.0:
            raise InputError("--band for prbs must start at 0 (use 'rbs' for a band-pass)", field="--band")


def _prbs_hold(args) -> int:
    """Samples per PRBS bit: a band [0, HI] holds each bit about 1/HI samples."""
    return 1 if args.band is None else max(1, round(1.0 / args.band[1]))


def _check_common(args) -> None:
    if args.seed is not None and args.seed < 0:
        raise InputError(f"--seed must be ≥ 0, got {args.seed}", field="--seed")
    if getattr(args, "Ts", None) is not None and not (math.isfinite(args.Ts) and args.Ts > 0):
        raise InputError(f"--Ts must be a finite number > 0 (seconds), got {args.Ts}", field="--Ts")


def _design_signal(args):
    """KIND 'design': the validated signal by default, a new realization on request."""
    _check_common(args)
    if not getattr(args, "design_file", None):
        raise InputError("KIND 'design' needs --from FILE (a design result JSON)", field="--from")
    if args.band is not None:
        raise InputError("--band does not apply to KIND 'design' (the design fixes the spectrum)",
                         field="--band")
    if args.power != 1.0:
        raise InputError("--power does not apply to KIND 'design' (the design fixes the power)",
                         field="--power")
    path = args.design_file
    try:
        if args.length is None and args.seed is None and args.period is None:
            values, rec = reproduce_signal(path)
            args.Ts = args.Ts if args.Ts is not None else rec.get("Ts")
            return Signal(values, kind=f"validated-{rec['kind']}", power=rec["power"], spectrum=None,
                          period=rec.get("period"), seed=rec.get("seed"),
                          info={"reproduces_validated": True, "role": rec.get("role", "input"),
                                "sha256": rec["sha256"], "method": rec["method"], "from": str(path)})
        d = load_design_spectrum(path)
    except OSError as exc:
        raise InputError(f"--from {path}: cannot read it ({exc.strerror or exc})", field="--from") from None
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f"--from {path}: not a design result JSON of idmpc design "
                         f"({type(exc).__name__}: {exc})", field="--from") from None
    rec = json.loads(Path(path).read_text()).get("signal") or {}
    n = args.length if args.length is not None else rec.get("N") or d.get("N")
    if n is None:
        raise InputError(f"--from {path} records no experiment length: give --length N", field="--length")
    if n < 1:
        raise InputError(f"--length must be ≥ 1, got {n}", field="--length")
    if args.period is not None and not 2 <= args.period <= n:
        raise InputError(f"--period must lie in [2, --length = {n}], got {args.period}", field="--period")
    # another realization: its seed is drawn if not given and recorded, so it can be made again
    seed = args.seed if args.seed is not None else int(np.random.SeedSequence().entropy % 2**63)
    sig = validated_signal(d["family"], d["parameters"], int(n), frequencies=d["frequencies"],
                           period=args.period or (d["period"] if args.length is None else None),
                           method=rec.get("method", "filter"), root_seed=seed)
    return Signal(sig.values, kind=sig.kind, power=sig.power, spectrum=sig.spectrum, period=sig.period,
                  seed=seed, info={**sig.info, "reproduces_validated": False, "seed": seed,
                                   "sha256": signal_digest(sig.values), "from": str(path)})


def _generated(args):
    if getattr(args, "design_file", None):
        raise InputError("--from applies to KIND 'design' only", field="--from")
    band = tuple(args.band) if args.band is not None else (0.0, 1.0)
    amp = float(np.sqrt(args.power))
    if args.kind == "white":
        return signals.white_noise(args.length, args.power, seed=args.seed)
    if args.kind == "prbs":
        return signals.prbs(args.length, amplitude=amp, hold=_prbs_hold(args), seed=args.seed)
    if args.kind == "rbs":
        return signals.random_binary(args.length, band=band, amplitude=amp, seed=args.seed)
    # multisine: flat spectrum over the band's DFT lines of one period
    P = args.period or args.length
    k = np.arange(1, P // 2 + 1)
    frac = k / (P / 2.0)
    k = k[(frac >= band[0]) & (frac <= band[1])]
    if k.size == 0:
        raise InputError(f"--band {band} holds no frequency 2πk/{P}; widen it or raise --period")
    return signals.multisine(args.length, 2 * np.pi * k / P, np.full(k.size, args.power / k.size),
                             period=P)


def _multichannel(args) -> int:
    """``--channels m``: m columns u1 … um from :func:`multichannel_signal`."""
    if args.kind == "design":
        raise InputError("--channels applies to white, rbs, prbs and multisine (a design has one input)",
                         field="--channels")
    _check_request(args)
    if args.combine is not None and args.combine not in COMBINATIONS[args.kind]:
        raise InputError(f"--combine {args.combine} does not apply to {args.kind}; use "
                         f"{' or '.join(COMBINATIONS[args.kind])}", field="--combine")
    sig = multichannel_signal(args.kind, args.length, args.channels, power=args.power,
                              combination=args.combine, hold=_prbs_hold(args),
                              band=tuple(args.band) if args.band is not None else (0.0, 1.0),
                              period=args.period, seed=args.seed)
    peak = float(np.max(np.abs(sig.values)))
    write_signal(args.out, sig.values, Ts=args.Ts, metadata={"period": sig.period, "amplitude": peak})
    # periodic patterns are orthogonal over whole periods: judge them there
    whole = len(sig) // sig.period if sig.period else None
    U = sig.values[: whole * sig.period] if whole else sig.values
    R = U.T @ U / U.shape[0]
    off = float(np.max(np.abs(R - np.diag(np.diag(R)))))
    print(json.dumps(to_jsonable({
        "file": str(args.out), "kind": sig.kind, "channels": sig.channels, "combination": sig.combination,
        "length": len(sig), "power": sig.powers.tolist(),
        "sample_power": np.mean(sig.values**2, axis=0).tolist(), "amplitude": peak,
        "largest_cross_correlation": off, "period": sig.period, "whole_periods": whole,
        "Ts": args.Ts, "seed": args.seed,
        **sig.info})))
    return 0


def run(args) -> int:
    if not str(args.out).lower().endswith(SIGNAL_SUFFIXES):
        raise InputError(f"--out must end in {', '.join(SIGNAL_SUFFIXES)}, got {args.out!r}", field="--out")
    check_output_file(args.out)
    if args.channels < 1:
        raise InputError(f"--channels must be ≥ 1, got {args.channels}", field="--channels")
    if args.channels > 1:
        return _multichannel(args)
    if args.combine is not None:
        raise InputError("--combine applies with --channels 2 or more", field="--combine")
    sig = make_signal(args)
    peak = float(np.max(np.abs(sig.values)))
    meta = {"period": sig.period, "amplitude": peak, "power": sig.sample_power}
    write_signal(args.out, sig.values, Ts=args.Ts, metadata=meta)
    info = {k: v for k, v in sig.info.items() if k != "seed"}
    print(json.dumps(to_jsonable({
        "file": str(args.out), "kind": sig.kind, "length": len(sig), "power": sig.power,
        "sample_power": sig.sample_power, "amplitude": peak, "crest_factor": sig.crest_factor,
        "period": sig.period, "Ts": args.Ts,
        "seed": sig.seed if args.kind == "design" else args.seed, **info,
    })))
    return 0
