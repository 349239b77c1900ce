"""The README's results table from measured runs: ``python -m mmt.scenarios.report_table``.

One command runs what the table publishes (lockstep, fixed seeds) and prints it as
Markdown: ``paper_session`` and ``estimation_limit`` over the seeds (default 1, 2, 3) and
MMT's part of the default ``delay_sweep`` (or an existing sweep folder, ``--sweep DIR``).
Each figure is the median over the seeds with its [min–max] and the seed count.

``--json FILE`` also writes every figure with its per-seed values (``docs/results.json``
is the published copy); ``tests/test_published_figures.py`` reruns one seed of each
source and asserts every published figure within the margin stated here (``Figure.margin``
and the table's "test margin" column): the figure the README shows is the figure the tests
hold. ``--readme FILE`` rewrites the table between the markers
``<!-- results-table:begin -->`` and ``<!-- results-table:end -->``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import statistics
import sys
import tempfile
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from mmt.core.errors import ConfigError
from mmt.scenarios.registry import resolve_scenario
from mmt.scenarios.runner import run_scenario

__all__ = [
    "DELAY_FIGURES",
    "FIGURES",
    "Figure",
    "delay_figure_values",
    "figure_values",
    "main",
    "markdown",
    "measure",
]

BEGIN = "<!-- results-table:begin -->"
END = "<!-- results-table:end -->"
DEFAULT_SEEDS = (1, 2, 3)

Report = dict[str, Any]


def _contact(rep: Report, obj: str) -> dict[str, Any] | None:
    found = [c for c in rep.get("contacts", []) if c.get("object") == obj]
    return found[0] if len(found) == 1 else None


def _c(obj: str, *path: str, scale: float = 1.0) -> Callable[[Report], Any]:
    """A figure of one contact of a run report (``None`` if missing)."""

    def get(rep: Report) -> Any:
        v: Any = _contact(rep, obj)
        for k in path:
            v = v.get(k) if isinstance(v, dict) else None
        return v * scale if isinstance(v, (int, float)) and not isinstance(v, bool) else v

    return get


@dataclasses.dataclass(frozen=True)
class Figure:
    """One published figure: a run report's value, its unit and the test's margin.

    ``margin``: the largest difference (in the figure's unit) between a regenerated run
    of a published seed and the published value of that seed that the tests accept;
    ``None`` for exact figures (models, verdicts)."""

    key: str
    label: str
    paper: str
    source: str  # "paper_session" | "estimation_limit"
    get: Callable[[Report], Any]
    unit: str = ""
    nd: int = 2
    margin: float | None = None


FIGURES: tuple[Figure, ...] = (
    Figure("steel.model", "model chosen, steel plate", "KV", "paper_session",
           _c("steel_plate", "model")),
    Figure("cube.model", "model chosen, silicone cube", "HC", "paper_session",
           _c("silicone_cube", "model")),
    Figure("steel.nrmse_pct", "NRMSE slave force vs estimate, steel", "1.16 %",
           "paper_session", _c("steel_plate", "nrmse_pct"), "%", 2, 0.05),
    Figure("cube.nrmse_pct", "NRMSE slave force vs estimate, silicone", "1.67 %",
           "paper_session", _c("silicone_cube", "nrmse_pct"), "%", 2, 0.05),
    Figure("steel.nrmse_truth_pct", "NRMSE estimate vs the simulated true force, steel", "–",
           "paper_session", _c("steel_plate", "nrmse_truth_pct"), "%", 2, 0.05),
    Figure("cube.nrmse_truth_pct", "NRMSE estimate vs the simulated true force, silicone",
           "–", "paper_session", _c("silicone_cube", "nrmse_truth_pct"), "%", 2, 0.05),
    Figure("steel.nrmse_prior_truth_pct",
           "a-priori NRMSE (θ before the sample) vs true force, steel", "–", "paper_session",
           _c("steel_plate", "nrmse_prior_truth_pct"), "%", 2, 0.05),
    Figure("cube.nrmse_prior_truth_pct",
           "a-priori NRMSE (θ before the sample) vs true force, silicone", "–",
           "paper_session", _c("silicone_cube", "nrmse_prior_truth_pct"), "%", 2, 0.05),
    Figure("steel.K_err_pct", "steel K vs series truth", "–", "paper_session",
           _c("steel_plate", "estimate_error", "K_pct"), "%", 2, 0.2),
    Figure("cube.n_err_abs", "silicone n vs series truth", "–", "paper_session",
           _c("silicone_cube", "estimate_error", "n_abs"), "", 3, 0.005),
    Figure("cube.K_err_pct", "silicone K vs series truth (trades off against n)", "–",
           "paper_session", _c("silicone_cube", "estimate_error", "K_pct"), "%", 1, 1.0),
    Figure("steel.convergence_truth_s", "parameter convergence vs series truth, steel",
           "< 1 s", "paper_session", _c("steel_plate", "convergence_truth_s"), "s", 2, 0.05),
    Figure("cube.convergence_truth_s", "parameter convergence vs series truth, silicone",
           "< 1 s", "paper_session", _c("silicone_cube", "convergence_truth_s"), "s", 2, 0.05),
    Figure("steel.convergence_s", "parameter convergence vs own end value, steel", "< 1 s",
           "paper_session", _c("steel_plate", "convergence_s"), "s", 2, 0.05),
    Figure("cube.convergence_s", "parameter convergence vs own end value, silicone", "< 1 s",
           "paper_session", _c("silicone_cube", "convergence_s"), "s", 2, 0.05),
    Figure("steel.force_error_ss_pct", "steady-state force error master vs slave, steel",
           "< 10 % (JND)", "paper_session", _c("steel_plate", "force_error_ss_pct"), "%", 1,
           0.3),
    Figure("cube.force_error_ss_pct", "steady-state force error master vs slave, silicone",
           "< 10 % (JND)", "paper_session", _c("silicone_cube", "force_error_ss_pct"), "%", 1,
           0.3),
    Figure("steel.K_kN_per_m", "stiffness identified on steel (robot-limited)", "≈ 17 kN/m",
           "paper_session", _c("steel_plate", "estimate", "K", scale=1e-3), "kN/m", 2, 0.1),
    Figure("steel.K_series_kN_per_m", "series stiffness of steel + tool mount (truth)", "–",
           "paper_session", _c("steel_plate", "truth", "K_series", scale=1e-3), "kN/m", 2,
           0.001),
    Figure("stable", "MMT stable, both objects", "yes", "paper_session",
           lambda rep: bool(rep.get("stable"))),
    Figure("wall.K_kN_per_m", "series stiffness limit k_r·k_o/(k_r + k_o) = 8 kN/m",
           "(analysed)", "estimation_limit", _c("wall", "estimate", "K", scale=1e-3), "kN/m",
           2, 0.05),
)  # fmt: skip

#: MMT under delay (from the delay sweep's points): (point figure, label, unit, nd, margin)
DELAY_FIGURES: tuple[tuple[str, str, str, int, float], ...] = (
    ("force_error_ss_pct", "force error ss", "%", 2, 0.5),
    ("nrmse_pct", "NRMSE vs measured (residual)", "%", 2, 0.1),
    ("position_error_settled_mm_median", "position error settled", "mm", 4, 0.005),
    ("nrmse_truth_pct", "NRMSE vs truth", "%", 2, 0.1),
    ("convergence_truth_s", "convergence vs truth", "s", 2, 0.1),
    ("peak_over_steady", "peak / steady", "", 2, 0.05),
    ("K_err_pct", "|K err|", "%", 2, 0.5),
    ("n_err_abs", "|n err|", "", 3, 0.01),
)
DELAY_SCRIPTS = ("steel_plate", "silicone_cube", "foam_block")


def figure_values(rep: Report, source: str) -> dict[str, Any]:
    """Every figure of ``source`` read from one run report."""
    return {f.key: f.get(rep) for f in FIGURES if f.source == source}


def delay_figure_values(point: dict[str, Any]) -> dict[str, Any]:
    """The delay figures of one sweep point (``sweep.json``'s ``points``)."""
    out = {k: point.get(k) for k, *_ in DELAY_FIGURES}
    out["stable"] = bool(point.get("stable"))
    out["models"] = point.get("models")
    return out


def delay_key(script: str, round_trip_ms: float) -> str:
    return f"{script}@{round(round_trip_ms)}ms"


def run_report(source: str, seed: int, out: Path, resume: bool = False) -> Report:
    """One lockstep run of ``source`` at ``seed`` in ``out`` (no recording, no plots);
    ``resume``: a completed run of the same scenario already in ``out`` is read, not rerun."""
    scn = resolve_scenario(source).with_overrides(seed=seed)
    if resume:
        from mmt.core.configio import to_dict
        from mmt.scenarios.sweep_backends import completed_report

        done = completed_report(out, to_dict(scn))
        if done is not None:
            return done
    outcome = run_scenario(scn, run_dir=out, clock="lockstep", rerun=["off"], quiet=True,
                           plots=False)  # fmt: skip
    if not outcome.ok:
        raise RuntimeError(f"{source} seed {seed}: {outcome.failure} (see {out})")
    return outcome.report


def _stats(per_seed: dict[str, Any]) -> dict[str, Any]:
    vals = [v for v in per_seed.values() if v is not None]
    out: dict[str, Any] = {"per_seed": per_seed, "n": len(vals)}
    if vals and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
        out.update(median=statistics.median(vals), min=min(vals), max=max(vals))
    else:
        out["values"] = sorted({json.dumps(v) for v in vals})
    return out


def measure(
    out_dir: Path, seeds: tuple[int, ...] = DEFAULT_SEEDS, sweep_dir: Path | None = None,
    jobs: int = 2, resume: bool = False,
) -> dict[str, Any]:  # fmt: skip
    """Run the sources over ``seeds`` (and the delay sweep unless ``sweep_dir`` holds one);
    the published figures with their per-seed values."""
    sources = sorted({f.source for f in FIGURES})
    jobs_list = [(s, seed) for s in sources for seed in seeds]
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        reps = list(
            pool.map(
                lambda j: run_report(j[0], j[1], out_dir / f"{j[0]}_s{j[1]}", resume), jobs_list
            )
        )
    per: dict[str, dict[str, Any]] = {}
    for (source, seed), rep in zip(jobs_list, reps, strict=True):
        for k, v in figure_values(rep, source).items():
            per.setdefault(k, {})[str(seed)] = v
    figures = {k: _stats(v) for k, v in per.items()}
    if sweep_dir is None:
        from mmt.scenarios.sweep import run_sweep

        sweep_dir = out_dir / "delay_sweep"
        scn = resolve_scenario("delay_sweep")
        assert scn.sweep is not None
        # the table shows MMT's points: the default grid's MMT part (every object, every
        # round trip, every seed) is run, the other controllers are not
        mmt_only = dataclasses.replace(scn.sweep, controllers=("mmt",))
        run_sweep(dataclasses.replace(scn, sweep=mmt_only), sweep_dir, jobs=jobs)
    sweep = json.loads((sweep_dir / "sweep.json").read_text())
    delay: dict[str, dict[str, Any]] = {}
    for p in sweep["points"]:
        if p["controller"] != "mmt":
            continue
        k = delay_key(p["script"], p["round_trip_ms"])
        for fk, v in delay_figure_values(p).items():
            delay.setdefault(k, {}).setdefault(fk, {})[str(p["seed"])] = v
    return {
        "seeds": list(seeds),
        "sweep_seeds": sweep.get("seeds"),
        "figures": figures,
        "delay": {k: {fk: _stats(v) for fk, v in d.items()} for k, d in delay.items()},
    }


def _fmt(x: Any, nd: int) -> str:
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.{nd}f}"
    return "–" if x is None else str(x).upper() if isinstance(x, str) else str(x)


def _cell(st: dict[str, Any], nd: int, unit: str = "") -> str:
    u = f" {unit}" if unit else ""
    if "median" not in st:
        vals = [json.loads(v) for v in st.get("values", [])]
        return " / ".join(_fmt(v, nd) for v in vals) + f" ({st['n']} seeds)"
    med, lo, hi = st["median"], st["min"], st["max"]
    rng = "" if lo == hi else f" [{lo:.{nd}f}–{hi:.{nd}f}]"
    return f"{med:.{nd}f}{rng}{u} ({st['n']} seeds)"


def markdown(res: dict[str, Any]) -> str:
    """The README's results tables from :func:`measure`'s result."""
    figs = res["figures"]
    lines = [
        f"Each figure: median over seeds {res['seeds']} [min–max] (lockstep, measured by"
        " `python -m mmt.scenarios.report_table`); `tests/test_published_figures.py` reruns"
        " seed 1 of every source and holds each figure within the test margin of the"
        " value published for that seed (`docs/results.json`).",
        "",
        "| figure | paper | mmt | test margin |",
        "| --- | --- | --- | --- |",
    ]
    for f in FIGURES:
        st = figs.get(f.key)
        if st is None:
            continue
        margin = "exact" if f.margin is None else f"± {f.margin:g} {f.unit}".rstrip()
        src = "" if f.source == "paper_session" else f" (`{f.source}`)"
        lines.append(f"| {f.label}{src} | {f.paper} | {_cell(st, f.nd, f.unit)} | {margin} |")
    seeds = res.get("sweep_seeds")
    lines += [
        "",
        f"MMT under delay (`delay_sweep`, median over seeds {seeds} [min–max]; stable: every"
        " seed stable; test margins: "
        + ", ".join(f"{lab} ± {m:g} {u}".rstrip() for _, lab, u, _, m in DELAY_FIGURES)
        + "):",
        "",
        "| object | round trip ms | stable | models | "
        + " | ".join(f"{lab}{f' {u}' if u else ''}" for _, lab, u, _, _ in DELAY_FIGURES)
        + " |",
        "|" + " --- |" * (4 + len(DELAY_FIGURES)),
    ]
    delay = res["delay"]

    def order(k: str) -> tuple[int, float]:
        sc, rtt = k.split("@")
        return (DELAY_SCRIPTS.index(sc) if sc in DELAY_SCRIPTS else 99, float(rtt[:-2]))

    for k in sorted(delay, key=order):
        d = delay[k]
        sc, rtt = k.split("@")
        stab = d["stable"]["per_seed"]
        n_ok = sum(bool(v) for v in stab.values())
        models = sorted({m for v in d["models"]["per_seed"].values() for m in (v or [])})
        cells = []
        for fk, _, _, nd, _ in DELAY_FIGURES:
            st = d.get(fk)
            cells.append("–" if st is None or "median" not in st else _cell(st, nd)[: -len(
                f" ({st['n']} seeds)")])  # fmt: skip
        lines.append(
            f"| {sc} | {rtt[:-2]} | {'yes' if n_ok == len(stab) else 'no'} ({n_ok}/{len(stab)})"
            f" | {','.join(models).upper()} | " + " | ".join(cells) + " |"
        )
    return "\n".join(lines) + "\n"


def replace_in_readme(readme: Path, table: str) -> None:
    text = readme.read_text()
    pat = re.compile(re.escape(BEGIN) + r".*?" + re.escape(END), re.S)
    if not pat.search(text):
        raise ConfigError(f"--readme: {readme} has no {BEGIN} … {END} markers")
    readme.write_text(pat.sub(lambda _: f"{BEGIN}\n{table}{END}", text))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(DEFAULT_SEEDS))
    ap.add_argument(
        "--sweep",
        type=Path,
        default=None,
        metavar="DIR",
        help="a finished delay_sweep folder (its sweep.json) instead of running it",
    )
    ap.add_argument("--out", type=Path, default=None, metavar="DIR", help="run folders")
    ap.add_argument("--resume", action="store_true", help="reuse the completed runs in --out DIR")
    ap.add_argument("--json", type=Path, default=None, metavar="FILE")
    ap.add_argument("--readme", type=Path, default=None, metavar="FILE")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)  # fmt: skip
    try:
        if args.sweep is not None and not (args.sweep / "sweep.json").is_file():
            raise ConfigError(f"--sweep: no sweep.json in {args.sweep}")
        with tempfile.TemporaryDirectory() as tmp:
            out = args.out or Path(tmp)
            if args.resume and args.out is None:
                raise ConfigError("--resume: needs --out DIR, the folder of the runs")
            res = measure(out, tuple(args.seeds), args.sweep, jobs=args.jobs, resume=args.resume)
        table = markdown(res)
        if args.json:
            args.json.write_text(json.dumps(res, indent=2) + "\n")
        if args.readme:
            replace_in_readme(args.readme, table)
    except ConfigError as err:
        print(f"report_table: {err}", file=sys.stderr)
        return 2
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
