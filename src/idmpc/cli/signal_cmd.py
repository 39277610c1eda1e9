"""``idmpc signal KIND --length N [--power P] [--band LO HI] [--seed S] --out FILE``."""

from __future__ import annotations

import numpy as np

from idmpc.errors import InputError

KINDS = ("white", "prbs", "rbs", "multisine", "design")


def register(sub) -> None:
    p = sub.add_parser(
        "signal", help="write an input signal (white, prbs, rbs, multisine) to CSV/.npy/.mat",
        description="Generate an identification input and write it to FILE (.csv with a "
        "header, .npy, or .mat). Prints a JSON line with its exact power and facts.",
    )
    p.add_argument("kind", choices=KINDS, help="signal type")
    p.add_argument("--length", "-n", type=int, required=True, help="number of samples N")
    p.add_argument("--power", type=float, default=1.0, help="power (variance) of the signal [default 1]")
    p.add_argument("--band", type=float, nargs=2, metavar=("LO", "HI"), default=None,
                   help="pass band as fractions of Nyquist, 0 ≤ LO < HI ≤ 1 [default 0 1]")
    p.add_argument("--seed", type=int, default=None, help="random seed (reproducible output)")
    p.add_argument("--period", type=int, default=None, help="period of a multisine [default N]")
    p.add_argument("--Ts", type=float, default=None, help="sampling period [s] for the time column")
    p.add_argument("--from", dest="design_file", default=None,
                   help="for KIND 'design': a design JSON (idmpc design's result.json)")
    p.add_argument("--out", "-o", required=True, help="output file: .csv, .npy or .mat")
    from idmpc.cli.design_cmd import add_memory_option

    add_memory_option(p)
    p.set_defaults(run=run)


def _make(args):
    import math

    from idmpc import signals

    if args.length < 1:
        raise InputError(f"--length must be ≥ 1, got {args.length}", field="--length")
    from idmpc.scenario.resources import check_memory

    check_memory(args.length * 8 * 6, f"a signal of --length {args.length}", "--length",
                 getattr(args, "max_memory", None))
    if not (math.isfinite(args.power) and args.power > 0):
        raise InputError(f"--power must be > 0 and finite, got {args.power}", field="--power")
    if args.seed is not None and args.seed < 0:
        raise InputError(f"--seed must be ≥ 0, got {args.seed}", field="--seed")
    if getattr(args, "Ts", None) is not None and not (math.isfinite(args.Ts) and args.Ts > 0):
        raise InputError(f"--Ts must be a finite number > 0 (seconds), got {args.Ts}", field="--Ts")
    if args.period is not None:
        if args.kind not in ("multisine", "design"):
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
    if args.kind == "design" and args.band is not None:
        raise InputError("--band does not apply to KIND 'design' (the design fixes the spectrum)",
                         field="--band")
    if args.kind == "design":
        from idmpc.design import load_design_spectrum, realize_parameters

        if not getattr(args, "design_file", None):
            raise InputError("KIND 'design' needs --from FILE (a design result JSON)", field="--from")
        try:
            d = load_design_spectrum(args.design_file)
        except OSError as exc:
            raise InputError(f"--from {args.design_file}: cannot read it ({exc.strerror or exc})",
                             field="--from") from None
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            if isinstance(exc, InputError):
                raise
            raise InputError(f"--from {args.design_file}: not a design result JSON of idmpc design "
                             f"({type(exc).__name__}: {exc})", field="--from") from None
        return realize_parameters(d["family"], d["parameters"], args.length,
                                  frequencies=d["frequencies"], seed=args.seed,
                                  period=args.period or d["period"])
    if getattr(args, "design_file", None):
        raise InputError("--from applies to KIND 'design' only")
    band = tuple(args.band) if args.band is not None else (0.0, 1.0)
    amp = float(np.sqrt(args.power))
    if args.kind == "white":
        if args.band is not None:
            raise InputError("--band does not apply to white noise; use 'rbs' or 'multisine'")
        return signals.white_noise(args.length, args.power, seed=args.seed)
    if args.kind == "prbs":
        if args.band is not None:
            if band[0] != 0.0:
                raise InputError("--band for prbs must start at 0 (use 'rbs' for a band-pass)")
            hold = max(1, round(1.0 / band[1]))
            return signals.prbs(args.length, amplitude=amp, hold=hold, seed=args.seed)
        return signals.prbs(args.length, amplitude=amp, seed=args.seed)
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


def run(args) -> int:
    import json

    from idmpc._output import check_output_file
    from idmpc.io import to_jsonable, write_signal

    if not str(args.out).lower().endswith((".csv", ".npy", ".mat")):
        raise InputError(f"--out must end in .csv, .npy or .mat, got {args.out!r}", field="--out")
    check_output_file(args.out)
    sig = _make(args)
    write_signal(args.out, sig.values, Ts=args.Ts)
    print(json.dumps(to_jsonable({
        "file": str(args.out), "kind": sig.kind, "length": len(sig), "power": sig.power,
        "sample_power": sig.sample_power, "crest_factor": sig.crest_factor,
        "period": sig.period, "seed": args.seed, **sig.info,
    })))
    return 0
