"""What the studies share: a long phase announced on stderr, the PSD part of an estimated
Hessian, the scenario's Hessian method, the resumable checkpoint log of a Monte Carlo, and
result.json + report.html as the last step of every study's outputs."""

from __future__ import annotations

import hashlib
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from idmpc import _checks
from idmpc.errors import InputError
from idmpc.io import append_record, write_json
from idmpc.report import write_report
from idmpc.scenario.base import ScenarioError, fail
from idmpc.validation.power import least_runs

__all__ = [
    "MPCXResult",
    "as_ran",
    "checkpoint_log",
    "meets_alpha",
    "phase",
    "psd_part",
    "search_log",
    "search_note",
    "search_runs",
    "seed_and_runs",
    "validation_bar",
    "verdict_runs",
    "write_result",
]


def as_ran(scenario: dict, seed, runs) -> dict:
    """The scenario as it ran: the seed and Monte Carlo size that were used, not the file's."""
    if seed is not None:
        scenario["seed"] = seed
    if runs is not None:
        scenario["validation"]["runs"] = runs
    return scenario



def phase(progress: bool, text: str) -> None:
    """One line on stderr as a long phase starts (``progress`` on): a run is never silent.

    Parameters
    ----------
    progress : bool
        Whether to print.
    text : str
        The phase.
    """
    if progress:
        print(f"  {text}", file=sys.stderr, flush=True)



def psd_part(H):
    w, V = np.linalg.eigh(0.5 * (H + H.T))
    return (V * np.maximum(w, 0.0)) @ V.T, float(w[0])



def checkpoint_log(folder, scenario, runs, seed, resume, name: str = "validation.jsonl"):
    """A checkpoint log in ``folder`` (None without a folder), after checking its header."""
    if folder is None:
        return None
    path = Path(folder) / name
    Path(folder).mkdir(parents=True, exist_ok=True)
    key = hashlib.sha256(json.dumps({"scenario": scenario.to_dict(), "runs": runs, "seed": seed},
                                    sort_keys=True, default=str).encode()).hexdigest()[:16]
    if path.exists():
        lines = path.read_text().splitlines()
        header = json.loads(lines[0]) if lines else {}
        if not resume:
            path.unlink()
        elif header.get("hash") != key:
            raise ScenarioError(f"{path}: the scenario, --mc or --seed changed since that run (hash "
                                f"{header.get('hash')} ≠ {key}); refusing to resume. Drop --resume to "
                                "start over")
        else:
            return path
    append_record(path, {"hash": key, "scenario": scenario.name, "runs": runs, "seed": seed})
    return path


def search_log(folder, scenario, runs, seed, resume):
    """The checkpoint log of the least-power searches (``power_search.jsonl`` in ``folder``;
    None without one): keyed like the validation's, so a resumed design does not search again."""
    return checkpoint_log(folder, scenario, runs, seed, resume, name="power_search.jsonl")


def search_runs(scenario, cap: int | None, notes: list) -> int:
    """Runs per power of the least-power searches (0: none): ``validation.power_runs``, never
    more than ``cap`` (the validation's runs, e.g. ``--mc``).

    Too few runs cannot show α at all (with every run passing, the interval's lower end
    1 − 1.96/M stays below α): asked for in the scenario that is its error, checked before any
    work; caused by a small ``cap`` the searches are skipped with a note saying so.
    """
    want = scenario.validation.power_runs
    if not want:
        return 0
    alpha = scenario.experiment.alpha
    fewest = least_runs(alpha)
    if want < fewest:
        fail("validation.power_runs", f"{want} runs per power cannot show a fraction ≥ α = {alpha} even "
             f"when every run meets the requirement (1 − 1.96/M ≥ α needs M ≥ {fewest}); use ≥ {fewest}, "
             "or 0 to skip the searches")
    runs = want if cap is None else min(want, cap)
    if runs < fewest:
        notes.append(f"the searches for the least powers meeting α were skipped: {runs} runs per power "
                     f"(the validation's) cannot show α = {alpha}; they need ≥ {fewest}")
        return 0
    return runs


def search_note(empirical: dict, seconds: float, total: float, notes: list) -> None:
    """A note with the least-power searches' share of the run (their cost is most of a design's)."""
    if empirical and total > 0:
        runs = sum(e.experiments for e in empirical.values())
        notes.append(f"the Monte Carlo searches for the least powers ({', '.join(empirical)}) took "
                     f"{seconds:.1f} s of {total:.1f} s ({100 * seconds / total:.0f} %; {runs} "
                     "identification experiments)")



def write_result(result, out, paths: list, provenance: dict | None) -> list:
    """result.json (with ``provenance``) and report.html embedding the figures among ``paths``,
    appended to ``paths`` — the last step of every design's outputs, linear or plant."""
    data = result.to_dict()
    if provenance is not None:
        data["provenance"] = provenance
    paths.append(write_json(Path(out) / "result.json", data))
    paths.append(write_report(Path(out) / "report.html", data, [p for p in paths if p.suffix == ".png"]))
    return paths


#: The most a Monte Carlo verdict may excuse: a fraction this far below α (three binomial
#: standard errors at α) still "meets" it. Fewer runs than make the tolerance this small
#: give no verdict (None): with 2 runs at α = 0.95, 1 good run would "meet" α.
VERDICT_TOLERANCE = 0.15


def verdict_runs(alpha: float) -> int:
    """The fewest Monte Carlo runs that give a verdict on α (tolerance ≤ VERDICT_TOLERANCE).

    Parameters
    ----------
    alpha : float
        The probability in (0, 1).

    Returns
    -------
    int
    """
    n = max(1, math.floor(9 * alpha * (1 - alpha) / VERDICT_TOLERANCE**2))
    while 3 * math.sqrt(alpha * (1 - alpha) / n) > VERDICT_TOLERANCE:   # (as meets_alpha computes it)
        n += 1
    return n


def meets_alpha(fraction: float, alpha: float, runs: int) -> bool | None:
    """Whether a Monte Carlo fraction is consistent with a probability ≥ α: at least α minus
    three binomial standard errors at α (the observed fraction's own error would excuse a
    low one); None (no verdict) from fewer than :func:`verdict_runs` runs.

    Parameters
    ----------
    fraction : float
        The fraction of runs that met the requirement.
    alpha : float
        The probability promised.
    runs : int
        The runs the fraction is of.

    Returns
    -------
    bool or None
    """
    if runs < verdict_runs(alpha):
        return None
    return bool(fraction >= alpha - 3 * math.sqrt(alpha * (1 - alpha) / runs))


def validation_bar(progress: bool, runs: int):
    """A progress bar over a Monte Carlo's chunks of 25 runs (None without ``progress``): with
    an ETA on a terminal, plain lines every ~10 % otherwise.

    Parameters
    ----------
    progress : bool
        Whether to show it.
    runs : int
        The Monte Carlo's runs.

    Returns
    -------
    tqdm or None
    """
    if not progress:
        return None
    from tqdm import tqdm  # lazy: only a run with progress shows a bar

    tty = sys.stderr.isatty()
    return tqdm(total=-(-runs // 25), desc="validation (chunks of 25 runs)", unit="chunk",
                mininterval=0.5 if tty else 30.0, ascii=not tty)


def seed_and_runs(scenario, seed, runs) -> tuple[int, int]:
    """The root seed and Monte Carlo size that run: the scenario's unless overridden (checked).

    Parameters
    ----------
    scenario : object
        A design scenario (its ``seed`` and ``validation.runs``).
    seed : int or None
        An override of the seed.
    runs : int or None
        An override of the runs: 0 (no validation) or ≥ 2.

    Returns
    -------
    seed, runs : int
    """
    seed = scenario.seed if seed is None else _checks.seed(seed, "seed")
    runs = scenario.validation.runs if runs is None else runs
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 0 or runs == 1:
        raise InputError(f"runs must be 0 (no validation) or an integer ≥ 2, got {runs!r}", field="runs")
    return seed, runs


@dataclass(frozen=True, eq=False)
class MPCXResult:
    """An MPC-with-excitation scenario, run (a linear plant or a nonlinear one).

    Attributes
    ----------
    summary : dict
        result.json's numbers (JSON-ready).
    with_excitation, without_excitation : object
        The loops' runs with the same noise (ExcitationRun or PlantExcitationRun), for the
        trajectory file and the figures.
    """

    summary: dict
    with_excitation: object
    without_excitation: object

    def to_dict(self) -> dict:
        """result.json's content (a copy of :attr:`summary`)."""
        return dict(self.summary)
