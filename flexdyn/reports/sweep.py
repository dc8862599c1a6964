"""Accuracy sweeps of ``compare``: both knobs, modes and time steps (FORMULATION.md sections
6 and 9).

A reduced model has two accuracy knobs: the mode count n (modal truncation) and the time
step, either a fixed dt or, with error control, the tolerance rtol. A sweep runs every
configuration (model, n, rtol or dt) of the grid against one reference, and asks, per
model, which configuration is cheapest for an error (:func:`cheapest_under`) and which are
worth having at all (:func:`pareto_front`: no other configuration is both cheaper and more
accurate).

The reference must be more accurate than anything it judges, so that a measured error is
the configuration's own and not the reference's: :func:`reference_settings`.

This module does not run models: :func:`run_sweep` takes a callable that turns a
configuration into an entry, in the shape of ``compare.reduced_entry`` (``model``,
``n_modes``, ``stable``, ``wall_time_s``, ``errors``, ``monitors``), to which it adds the
step knob (``rtol``, ``dt``) and the configuration's ``label``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from itertools import product
from typing import Callable, Iterable, Sequence

from flexdyn.errors import InputError
from flexdyn.reports.scores import main_component_error

THRESHOLDS = (1e-2, 1e-3)      # the errors report.md asks about: 1 % and 0.1 %
REFERENCE_RTOL_FACTOR = 10.0   # reference rtol = min(swept rtols) / 10
REFERENCE_DT_FACTOR = 4.0      # reference dt = min(swept dts) / 4


@dataclass(frozen=True)
class Config:
    """One configuration of a sweep: a model, its mode count and its step knob (``rtol``
    for error-controlled steps, ``dt`` for a fixed step; both None: the scene's step)."""

    model: str
    n: int
    rtol: float | None = None
    dt: float | None = None

    @property
    def label(self) -> str:
        """``n=8, rtol=1e-04``: the configuration in a plot or a table."""
        knob = (f", rtol={self.rtol:.3g}" if self.rtol is not None else "") + \
               (f", dt={self.dt:.3g}" if self.dt is not None else "")
        return f"n={self.n}{knob}"

    @property
    def short_label(self) -> str:
        """``8/1e-04`` (n/rtol), ``8/dt 0.001`` or ``n=8``: a point's label in a plot."""
        if self.rtol is not None:
            return f"{self.n}/{self.rtol:.0e}" + (f" dt {self.dt:g}" if self.dt is not None else "")
        return f"{self.n}/dt {self.dt:g}" if self.dt is not None else f"n={self.n}"

    @property
    def name(self) -> str:
        """A directory name: ``kg-n8``, ``kg-n8-rtol0.0001``, ``kg-n8-dt0.001``."""
        return (f"{self.model}-n{self.n}" + (f"-rtol{self.rtol:g}" if self.rtol is not None else "")
                + (f"-dt{self.dt:g}" if self.dt is not None else ""))


def _checked(values: Iterable[float] | None, what: str) -> list[float]:
    values = [float(v) for v in values or ()]
    bad = [v for v in values if not (math.isfinite(v) and v > 0)]
    if bad:
        raise ValueError(f"{what} must be positive and finite, got {bad[0]}")
    return sorted(set(values), reverse=True)      # loosest first


def configurations(models: Sequence[str], mode_counts: Sequence[int],
                   rtols: Iterable[float] | None = None,
                   dts: Iterable[float] | None = None) -> list[Config]:
    """The grid: every model at every mode count and every step knob, error-controlled
    (each rtol) and fixed (each dt). With neither, one configuration per model and mode
    count at the scene's step (``compare`` as it was). Duplicates are dropped; the knobs
    run from the loosest to the tightest."""
    counts = list(dict.fromkeys(int(n) for n in mode_counts))
    if not counts or min(counts) < 1:
        raise ValueError(f"mode counts must be positive whole numbers, got {list(mode_counts)}")
    knobs = [(r, None) for r in _checked(rtols, "rtol")] + \
            [(None, d) for d in _checked(dts, "dt")]
    return [Config(m, n, r, d) for m, n, (r, d) in
            product(dict.fromkeys(models), counts, knobs or [(None, None)])]


@dataclass(frozen=True)
class ReferenceSettings:
    """The reference's step knob: ``rtol`` (for a reference model with error control) and
    ``dt`` (its step without error control; with it, the output grid and first trial step).
    None: the scene's own."""

    rtol: float | None = None
    dt: float | None = None


def reference_rtol(rtols: Iterable[float]) -> float:
    """min(rtols) / 10. The global error of error-controlled generalized-alpha steps is
    proportional to rtol (FORMULATION.md section 9; tests/test_adaptive.py measures a slope
    of 1), so the reference's error is ~10x below the tightest configuration's: that one's
    measured error is its own to ~10 %."""
    return min(_checked(rtols, "rtol")) / REFERENCE_RTOL_FACTOR


def reference_dt(dts: Iterable[float]) -> float:
    """min(dts) / 4. Generalized-alpha is second order (FORMULATION.md section 4): a
    quarter of the step has 1/16 of the error, so the smallest swept step's measured
    error is its own to ~6 %."""
    return min(_checked(dts, "dt")) / REFERENCE_DT_FACTOR


def reference_settings(rtols: Iterable[float] | None = None,
                       dts: Iterable[float] | None = None, scene_dt: float | None = None,
                       adaptive: bool = True) -> ReferenceSettings:
    """The reference's knobs, tighter than any swept.

    A reference model with error control (``adaptive``) runs at :func:`reference_rtol` of
    the swept tolerances; one without runs at a fixed step, :func:`reference_dt` of the
    swept steps, or, with only tolerances swept, a quarter of the scene's step (the best
    such a model offers; that it is below the tightest tolerance's error is then the
    reader's to judge from the errors: they stop falling where it is not). A sweep of
    nothing keeps the scene's step. ValueError if a fixed-step reference has no step to
    refine (tolerances only and no ``scene_dt``).
    """
    rtols, dts = _checked(rtols, "rtol"), _checked(dts, "dt")
    rtol = reference_rtol(rtols) if rtols and adaptive else None
    if dts:
        dt = reference_dt(dts)
    elif rtols and not adaptive:
        if not scene_dt:
            raise ValueError("the reference model has no error control: it runs at a quarter "
                             "of the scene's step, and the scene has no dt")
        dt = scene_dt / REFERENCE_DT_FACTOR
    else:
        dt = None
    return ReferenceSettings(rtol, dt)


def tighter_than_all(reference: ReferenceSettings, configs: Iterable[Config]) -> bool:
    """Whether the reference is tighter than every configuration's swept knob: a smaller
    rtol than each swept tolerance (or, for a reference without error control, a fixed
    step of its own) and a smaller step than each swept step."""
    for c in configs:
        if c.rtol is not None and not (reference.rtol < c.rtol if reference.rtol is not None
                                       else reference.dt is not None):
            return False
        if c.dt is not None and not (reference.dt is not None and reference.dt < c.dt):
            return False
    return True


def main_error(entry: dict) -> float | None:
    """The entry's main error (``scores.main_component_error``), or None for an unstable
    entry or one without a moving monitor."""
    return main_component_error(entry) if entry.get("stable", False) else None


def entry_cost(entry: dict, cost: str = "online") -> float:
    """Wall time of an entry: ``online`` (the time stepping) or ``total`` (offline +
    online)."""
    w = entry["wall_time_s"]
    if cost == "online":
        return float(w["online"])
    if cost == "total":
        return float(w["online"] + w["offline"])
    raise ValueError(f"cost must be 'online' or 'total', got {cost!r}")


def pareto_front(points: Iterable[Sequence]) -> list:
    """The non-dominated points, sorted by cost: a point (cost, error, ...) is dominated
    when another is no costlier and no less accurate, and better in one of the two. Of
    points with equal cost and error the first is kept. Points whose error is None or not
    finite are left out (an unstable run has no error to trade)."""
    valid = [(i, p) for i, p in enumerate(points)
             if p[1] is not None and math.isfinite(p[0]) and math.isfinite(p[1])]
    front, best = [], math.inf
    for _, p in sorted(valid, key=lambda ip: (ip[1][0], ip[1][1], ip[0])):
        if p[1] < best:
            front.append(p)
            best = p[1]
    return front


def model_front(entries: Iterable[dict], model: str, cost: str | Callable = "online",
                error: Callable[[dict], float | None] = main_error) -> list[dict]:
    """The Pareto front of one model's entries (:func:`pareto_front`), as entries."""
    price = cost if callable(cost) else (lambda e: entry_cost(e, cost))
    pts = [(price(e), error(e), i, e) for i, e in enumerate(entries) if e["model"] == model]
    return [p[3] for p in pareto_front(pts)]


@dataclass
class Choice:
    """The cheapest entry of a model under an error threshold (None if none is), and its
    most accurate entry (what was achieved; None if no entry is stable)."""

    threshold: float
    entry: dict | None
    best: dict | None


def cheapest_under(entries: Sequence[dict], threshold: float, cost: str | Callable = "online",
                   error: Callable[[dict], float | None] = main_error) -> dict[str, Choice]:
    """Per model, the cheapest configuration whose main error is below ``threshold``
    (ties in cost: the more accurate, then the first), and the most accurate one. Unstable
    entries and entries without an error never qualify."""
    price = cost if callable(cost) else (lambda e: entry_cost(e, cost))
    out = {}
    for model in dict.fromkeys(e["model"] for e in entries):
        scored = [(price(e), error(e), i, e) for i, e in enumerate(entries)
                  if e["model"] == model and error(e) is not None]
        under = [s for s in scored if s[1] < threshold]
        cheapest = min(under, key=lambda s: s[:3], default=None)
        best = min(scored, key=lambda s: (s[1], s[0], s[2]), default=None)
        out[model] = Choice(threshold, cheapest and cheapest[3], best and best[3])
    return out


def entry_config(entry: dict) -> Config:
    """The configuration an entry was run at."""
    return Config(entry["model"], entry["n_modes"], entry.get("rtol"), entry.get("dt"))


def entry_label(entry: dict) -> str:
    """``n=8, rtol=0.0001`` for an entry (:attr:`Config.label`)."""
    return entry_config(entry).label


def parse_values(text: str, option: str) -> list[float]:
    """``1e-3,1e-4`` -> [0.001, 0.0001] for a command-line list such as ``--rtol``; bad
    input (not a number, not positive, not finite, empty) -> InputError naming ``option``."""
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
        if not values:
            raise ValueError
        _checked(values, option)
    except ValueError:
        raise InputError(option, f"expected positive numbers, comma-separated, not {text!r}")
    return list(dict.fromkeys(values))


def run_sweep(scene, run_config: Callable[[Config], dict], reference: ReferenceSettings,
              configs: Sequence[Config], stage=None) -> dict:
    """Run every configuration and summarize the sweep.

    Parameters
    ----------
    scene
        The scene (its name and step go into the summary).
    run_config
        ``run_config(config) -> entry``: runs one configuration against the reference and
        returns its entry (``compare.reduced_entry``'s shape).
    reference
        The reference's settings; it must be tighter than every configuration
        (:func:`reference_settings`), else ValueError.
    configs
        The grid (:func:`configurations`).
    stage
        A ``progress.Stage`` to step once per configuration, or None.

    Returns
    -------
    ``{"entries": [...], "sweep": {...}}``: the entries with ``rtol``, ``dt`` and ``label``
    added, and the summary of :func:`sweep_summary` (for ``report.json``'s ``sweep``).
    """
    if not tighter_than_all(reference, configs):
        raise ValueError(f"the reference ({reference}) is not tighter than every swept "
                         "configuration")
    entries = []
    for config in configs:
        if stage is not None:
            stage.step(f"{config.model}, {config.label}")
        entry = dict(run_config(config))
        entry.update(rtol=config.rtol, dt=config.dt, label=config.label)
        entries.append(entry)
    scene_dt = getattr(scene, "dt", None)
    return {"entries": entries, "sweep": sweep_summary(entries, reference, configs, scene_dt)}


def _choice_json(entry: dict | None) -> dict | None:
    if entry is None:
        return None
    return {"label": entry_label(entry), "error": main_error(entry),
            "online_s": entry_cost(entry, "online"), "total_s": entry_cost(entry, "total")}


def sweep_summary(entries: Sequence[dict], reference: ReferenceSettings,
                  configs: Sequence[Config] = (), scene_dt: float | None = None,
                  cost: str = "online") -> dict:
    """``report.json``'s ``sweep``: the reference's knobs, the grid, per model the Pareto
    fronts (online and total cost) and the cheapest configuration under each of
    ``THRESHOLDS`` (or None, with the best achieved)."""
    models = list(dict.fromkeys(e["model"] for e in entries))
    cheapest = {m: {} for m in models}
    for threshold in THRESHOLDS:
        for m, choice in cheapest_under(entries, threshold, cost).items():
            cheapest[m][f"{threshold:g}"] = _choice_json(choice.entry)
            cheapest[m]["best"] = _choice_json(choice.best)
    return {"reference": asdict(reference), "scene_dt": scene_dt, "cost": cost,
            "configurations": [dict(asdict(c), label=c.label) for c in configs],
            "thresholds": list(THRESHOLDS),
            "pareto": {m: {c: [entry_label(e) for e in model_front(entries, m, c)]
                           for c in ("online", "total")} for m in models},
            "cheapest": cheapest}


def _percent(x: float) -> str:
    return f"{100 * x:.2g} %"


def _choice_cell(choice: Choice) -> str:
    if choice.entry is not None:
        e = choice.entry
        return (f"{entry_label(e)}: {_percent(main_error(e))}, online "
                f"{entry_cost(e, 'online'):.3g} s (total {entry_cost(e, 'total'):.3g} s)")
    if choice.best is None:
        return "none (no stable configuration)"
    return f"none (best: {entry_label(choice.best)} at {_percent(main_error(choice.best))})"


def sweep_report_lines(report: dict, cost: str = "online") -> list[str]:
    """``report.md``'s lines on the sweep: per model the cheapest configuration whose main
    error is under 1 % and under 0.1 % (or the best achieved), and its Pareto front."""
    entries = report["entries"]
    if not entries:
        return []
    models = list(dict.fromkeys(e["model"] for e in entries))
    choices = {t: cheapest_under(entries, t, cost) for t in THRESHOLDS}
    ref = report.get("sweep", {}).get("reference") or {}
    if ref.get("rtol") is not None:
        knobs = (f" (run at rtol = {ref['rtol']:g}, 1/{REFERENCE_RTOL_FACTOR:g} of the tightest "
                 "tolerance swept)")
    elif ref.get("dt") is not None:
        knobs = (f" (run at a fixed dt = {ref['dt']:g}, 1/{REFERENCE_DT_FACTOR:g} of the "
                 "smallest step swept or given)")
    else:
        knobs = ""
    lines = ["", "## Cheapest configuration per model", "",
             f"Cost: {cost} wall time. Error: the largest relative L2 error over the moving "
             "monitors' dominant components, against the reference" + knobs + ".",
             "", "| model | " + " | ".join(f"error < {_percent(t)}" for t in THRESHOLDS)
             + f" | Pareto front ({cost}: cheapest first) |",
             "|---|" + "---|" * (len(THRESHOLDS) + 1)]
    for m in models:
        front = " -> ".join(f"{entry_label(e)} ({_percent(main_error(e))})"
                            for e in model_front(entries, m, cost)) or "-"
        lines.append(f"| {m} | " + " | ".join(_choice_cell(choices[t][m]) for t in THRESHOLDS)
                     + f" | {front} |")
    unstable = [f"{e['model']} {entry_label(e)}" for e in entries if not e.get("stable", False)]
    if unstable:
        lines += ["", "Unstable (no error, never chosen): " + ", ".join(unstable) + "."]
    return lines


def knob_text(entry: dict) -> str:
    """``, rtol 0.001`` or ``, dt 0.002`` after an entry's mode count in a table; empty for
    an entry at the scene's step (report.md reads as before a sweep)."""
    return "".join(f", {k} {entry[k]:g}" for k in ("rtol", "dt") if entry.get(k) is not None)
