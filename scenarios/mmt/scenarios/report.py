"""The run folder's report: ``report.json``, ``report.md`` and PNG plots (paper Fig. 4–7).

Reads ``telemetry_slave.npz``, ``telemetry_master.npz``, ``node_*.json`` and
``status.json``; the figures are defined in :mod:`mmt.scenarios.evaluation`.
A run that failed (a process died, Ctrl-C) still gets a report that says so, computed
from the telemetry that was flushed up to the fault.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mmt.core.perception import JND_FRACTION
from mmt.runtime.telemetry import load_telemetry
from mmt.scenarios.config import ScenarioConfig
from mmt.scenarios.evaluation import evaluate_run, object_contact_segments, update_force_step
from mmt.scenarios.phantom import (
    master_rows_tracked,
    phantom_figures,
    phantom_markdown,
    tick_offset,
)

__all__ = ["object_truths", "write_report"]


def object_truths(scn: ScenarioConfig) -> list[dict[str, Any]]:
    """Ground truth of each object; ``K_series`` where a compliant mount is in series."""
    scene = scn.slave.scene
    k_r = scn.slave.tool.mount_stiffness_N_per_m
    out = []
    for obj in scene.objects:
        mat = scene.materials[obj.material]
        truth: dict[str, Any] = {"law": mat.law, "K": mat.stiffness, "B": mat.damping}
        if mat.law == "hc":
            truth["n"] = mat.exponent
            truth["mount_N_per_m"] = k_r  # the evaluation fits the series law per contact
            if k_r > 0:
                truth["note"] = (
                    f"the material's law; the estimator sees it in series with the tool "
                    f"mount (k_r = {k_r:g} N/m), which makes the apparent K lower"
                )
        elif mat.law == "kv":
            truth["n"] = 1.0
            truth["K_series"] = (
                mat.stiffness * k_r / (mat.stiffness + k_r) if k_r > 0 else mat.stiffness
            )
        else:
            truth["maxwell_K"] = mat.maxwell_stiffness_N_per_m
            truth["maxwell_B"] = mat.maxwell_damping_Ns_per_m
        out.append({"name": obj.name, "material": obj.material, "truth": truth})
    return out


def hold_mask(scn: ScenarioConfig, master: dict[str, NDArray[Any]]) -> NDArray[np.bool_]:
    """Ticks where the simulated operator runs a ``hold`` segment (master clock)."""
    segs = scn.master.operator.segments
    kinds = np.array([s.kind == "hold" for s in segs] + [False], dtype=bool)
    phase = np.clip(np.asarray(master["phase"], dtype=np.int64), 0, len(segs))
    return kinds[phase]


def realign_rows(
    slave: dict[str, NDArray[Any]], master: dict[str, NDArray[Any]], offset: int
) -> tuple[dict[str, NDArray[Any]], dict[str, NDArray[Any]]]:
    """Drop leading rows so that master row ``k`` and slave row ``k + d`` are the same pose.

    ``offset`` o (:func:`mmt.scenarios.phantom.tick_offset`): master row ``k`` is judged at
    slave row ``k + d + o``. o < 0 drops the first −o master rows, o > 0 the first o slave
    rows; every column moves with its rows (``t_s`` and ``tick`` keep their values).
    0: the telemetry as recorded (lockstep, where both counts advance together)."""
    if offset < 0:
        master = {k: v[-offset:] for k, v in master.items()}
    elif offset > 0:
        slave = {k: v[offset:] for k, v in slave.items()}
    return slave, master


def traffic(node_m: dict[str, Any], node_s: dict[str, Any], sim_s: float) -> dict[str, Any]:
    """Messages/s and bytes/s per direction over the simulated time.

    ``msgs`` / ``msgs_per_s``: the messages the sender's ticks emitted into the link
    (``outbound.sent``, counted per tick: the same for the same seed in lockstep at every
    delay). ``link_msgs_per_s``, ``bytes_per_s`` and ``frame_bytes_per_s`` are the link
    layer's end-of-run counters: what had left the delay line when the node stopped, so
    above 0 ms they depend on how the run's last round trip met the shutdown (not
    deterministic). ``bytes_per_s``: the encoded messages (one frame per message);
    lockstep batches ticks into frames, so the frame bytes depend on the clock. s2m
    ``estimates``: the parameter-carrying replies the slave's ticks sent (the perceptual
    deadband's output, counted per tick; the rest are heartbeats)."""
    out: dict[str, Any] = {}
    for d, node in (("m2s", node_m), ("s2m", node_s)):
        ls = node.get("link_stats") or {}
        link_msgs, mb, fb = ls.get("msgs_tx"), ls.get("msg_bytes_tx"), ls.get("bytes_tx")
        sent = (node.get("outbound") or {}).get("sent")
        msgs = sent if sent is not None else link_msgs
        per_s = lambda x: x / sim_s if x is not None and sim_s > 0 else None  # noqa: E731
        out[d] = {
            "msgs": msgs,
            "msgs_per_s": per_s(msgs),
            "link_msgs_per_s": per_s(link_msgs),
            "bytes_per_s": per_s(mb),
            "frame_bytes_per_s": per_s(fb),
        }
    ex = node_s.get("extra") or {}
    est = ex.get("estimates_sent")
    out["s2m"]["estimates"] = est
    out["s2m"]["estimates_per_s"] = est / sim_s if est is not None and sim_s > 0 else None
    out["s2m"]["deadband_jnd"] = ex.get("deadband_jnd")
    return out


def _load(path: Path) -> dict[str, NDArray[Any]] | None:
    """A node's telemetry: the final file, or its checkpoints if the node was killed."""
    return load_telemetry(path)


def _load_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}


def _fmt(x: Any, nd: int = 2) -> str:
    if x is None:
        return "–"
    if isinstance(x, float):
        if not math.isfinite(x):
            return "–"
        if abs(x) >= 1e4:
            return f"{x:.3g}"
        return f"{x:.{nd}f}"
    return str(x)


def _markdown(rep: dict[str, Any]) -> str:
    d = rep["delay_ms"]
    lines = [
        f"# Run report: {rep['scenario']}",
        "",
        f"- controller: **{rep['controller']}**, clock: {rep['clock']}, seed {rep['seed']}",
        f"- delay configured: m2s {d['m2s']:g} ms, s2m {d['s2m']:g} ms; measured median: "
        f"m2s {_fmt(rep['delay_measured_ms'].get('m2s'))} ms, "
        f"s2m {_fmt(rep['delay_measured_ms'].get('s2m'))} ms",
        f"- outcome: **{rep['outcome']}**" + (f" ({rep['failure']})" if rep["failure"] else ""),
        f"- stable: **{rep['stable']}**",
        f"- position error master vs slave: median {_fmt(rep['position_error_mm']['median'])} mm,"
        f" max {_fmt(rep['position_error_mm']['max'])} mm",
        f"- timing: {_fmt(rep['timing']['sim_s'])} s simulated in {_fmt(rep['timing']['wall_s'])}"
        f" s wall (×{_fmt(rep['timing']['speed_factor'])})",
        "",
    ]
    tr = rep.get("traffic")
    if tr:
        s2m, m2s = tr["s2m"], tr["m2s"]
        lines.insert(
            -1,
            f"- traffic: m2s {_fmt(m2s['msgs_per_s'], 0)} msg/s, {_fmt(m2s['bytes_per_s'], 0)}"
            f" B/s; s2m {_fmt(s2m['msgs_per_s'], 0)} msg/s, {_fmt(s2m['bytes_per_s'], 0)} B/s,"
            f" of which estimates {_fmt(s2m.get('estimates_per_s'), 1)}/s (deadband JND"
            f" {s2m.get('deadband_jnd')})",
        )
    off = rep.get("tick_offset_ticks") or 0
    if rep.get("realtime") and off:
        where = "behind" if off < 0 else "ahead of"
        lines.insert(
            -1,
            f"- realtime tick counts: the slave's ran {abs(off)} ticks {where} the master's"
            " (start-up; from the command it tracked): rows re-indexed for the figures",
        )
    sat = rep.get("torque_saturation_ticks")
    if sat is not None:
        lines.insert(
            -1,
            f"- robot limits: joint torque saturation ticks (joints 1–7) {sat} at ratings "
            f"{rep.get('joint_torque_limit_Nm')} N·m; contact-force limiter active "
            f"{rep.get('force_limit_clamped_ticks')} ticks; peak measured force "
            f"{_fmt(rep.get('f_meas_peak_N'))} N",
        )
    if rep.get("realtime"):
        for role, rt in rep["realtime"].items():
            lines.insert(
                -1,
                f"- realtime {role}: mean rate {_fmt(rt['mean_rate_hz'], 1)} Hz, late ticks "
                f"{rt['late_ticks']} (a bare loop {rt.get('bare_loop') or 'here'}, same "
                f"duration: {rt['bare_loop_late_ticks']}); tick compute median "
                f"{_fmt(rt.get('compute_p50_us'), 0)} µs, "
                f"p99 {_fmt(rt.get('compute_p99_us'), 0)} µs",
            )
    if rep["contacts"]:
        lines += [
            "| object | axis | model | K est | K truth (series) | n est | n truth (series) |"
            " NRMSE % | NRMSE vs truth % | conv. s | force err ss % | onset peak N |"
            " peak / steady | stable |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for c in rep["contacts"]:
            ts = c.get("truth_series") or {}
            e = c["estimate"]
            lines.append(
                f"| {c['object']} | {c['axis']} | {c['model']} | {_fmt(e.get('K'))} |"
                f" {_fmt(ts.get('K'))} | {_fmt(e.get('n'), 3)} | {_fmt(ts.get('n'), 3)} |"
                f" {_fmt(c['nrmse_pct'])} | {_fmt(c.get('nrmse_truth_pct'))} |"
                f" {_fmt(c['convergence_s'])} | {_fmt(c['force_error_ss_pct'])} |"
                f" {_fmt(c['onset_force_peak_N'])} | {_fmt(c.get('peak_over_steady'))} |"
                f" {c['stable']} |"
            )
        lines += [
            "",
            "K / n truth (series): what the kinematics can identify, the material in series"
            " with the unmeasured tool mount (KV exact; HC fitted over the contact's force"
            " range). NRMSE: the estimate's force prediction against the measured force (the"
            " paper's); vs truth: against the simulated true contact force.",
        ]
    else:
        lines.append("No contact with any object.")
    if rep.get("phantom") is not None:
        lines += ["", *phantom_markdown(rep["phantom"])]
    lines.append("")
    return "\n".join(lines)


def _plots(
    run_dir: Path,
    slave: dict[str, NDArray[Any]],
    master: dict[str, NDArray[Any]],
    contacts: list[dict[str, Any]],
    dt_s: float,
    delay_m2s_s: float,
) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plot_dir = run_dir / "plots"
    plot_dir.mkdir(exist_ok=True)
    written: list[str] = []
    n = min(len(slave["t_s"]), len(master["t_s"]))
    t = slave["t_s"][:n]
    shift = round(delay_m2s_s / dt_s)
    for i, c in enumerate(contacts):
        a = "xyz".index(c["axis"])
        i0 = round((c["t_onset_s"] - 0.2) / dt_s)
        i1 = round((c["t_end_s"] + 0.2) / dt_s)
        i0, i1 = max(0, i0), min(n, i1)
        ts = t[i0:i1]
        name = f"{i:02d}_{c['object']}"
        # parameters (paper Fig. 4/5)
        th_kv = slave["est_theta_kv"][i0:i1, a]
        th_hc = slave["est_theta_hc"][i0:i1, a]
        fig, axes = plt.subplots(3, 1, figsize=(7, 6.5), sharex=True)
        if c["model"] == "hc":
            k = np.exp(np.clip(th_hc[:, 0], -50, 50))
            axes[0].plot(ts, k, label="K_hc [N/m^n]")
            axes[1].plot(ts, th_hc[:, 1] * k, label="B_hc")
            axes[2].plot(ts, th_hc[:, 2], label="n_hc")
        else:
            axes[0].plot(ts, th_kv[:, 0], label="K_kv [N/m]")
            axes[1].plot(ts, th_kv[:, 1], label="B_kv [Ns/m]")
            axes[2].plot(ts, slave["est_model"][i0:i1, a], label="model (1 KV, 2 HC)")
        truth = c["truth"]
        k_truth = (c.get("truth_series") or {}).get("K")
        if k_truth is not None and c["model"] == ("hc" if truth.get("law") == "hc" else "kv"):
            axes[0].axhline(k_truth, color="k", ls="--", lw=0.8, label="truth")
        for ax in axes:
            ax.legend(loc="best", fontsize=8)
            ax.grid(alpha=0.3)
        axes[0].set_title(f"{c['object']}: estimated parameters ({c['model']}), axis {c['axis']}")
        axes[-1].set_xlabel("t [s]")
        fig.tight_layout()
        p = plot_dir / f"{name}_parameters.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        written.append(str(p.relative_to(run_dir)))
        # forces (paper Fig. 6/7): slave measured vs master rendered, and the error
        f_s = slave["f_meas_N"][np.clip(np.arange(i0, i1) + shift, 0, n - 1), a]
        f_m = master["f_ve_N"][i0:i1, a]
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
        axes[0].plot(ts, f_s, label="slave measured (at the same pose)")
        axes[0].plot(ts, f_m, "--", label="master rendered")
        axes[0].set_xlabel("t [s]")
        axes[0].set_ylabel("force [N]")
        axes[0].legend(fontsize=8)
        axes[0].grid(alpha=0.3)
        err = f_m - f_s
        band = JND_FRACTION * np.abs(f_s)
        axes[1].plot(ts, err, label="rendered − measured")
        axes[1].fill_between(
            ts, -band, band, color="g", alpha=0.2, label=f"JND ±{100 * JND_FRACTION:g} %"
        )
        axes[1].set_xlabel("t [s]")
        axes[1].set_ylabel("force error [N]")
        axes[1].legend(fontsize=8)
        axes[1].grid(alpha=0.3)
        fig.suptitle(f"{c['object']}: force master vs slave")
        fig.tight_layout()
        p = plot_dir / f"{name}_forces.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        written.append(str(p.relative_to(run_dir)))
    return written


def write_report(
    run_dir: Path,
    scn: ScenarioConfig,
    *,
    clock: str,
    status: dict[str, Any],
    plots: bool = True,
) -> dict[str, Any]:
    """Evaluate the run folder and write report.json / report.md / plots; return the report.

    ``plots`` False: no PNGs (a sweep point's figures need none, and drawing them took
    longer than evaluating the run)."""
    slave = _load(run_dir / "telemetry_slave.npz")
    master = _load(run_dir / "telemetry_master.npz")
    node_s = _load_json(run_dir / "node_slave.json")
    node_m = _load_json(run_dir / "node_master.json")
    dt = scn.dt_s
    m2s_s = scn.link.m2s.delay_ms / 1e3
    failure = status.get("failure")
    rep: dict[str, Any] = {
        "scenario": scn.name,
        "controller": scn.controller,
        "clock": clock,
        "seed": scn.seed,
        "delay_ms": {"m2s": scn.link.m2s.delay_ms, "s2m": scn.link.s2m.delay_ms},
        "delay_measured_ms": {
            "m2s": (node_s.get("delay_in_ms") or {}).get("median_ms"),
            "s2m": (node_m.get("delay_in_ms") or {}).get("median_ms"),
        },
        "outcome": _outcome(failure, bool(status.get("interrupted"))),
        "failure": failure,
        "stable": False,
        "contacts": [],
        "position_error_mm": {"median": None, "max": None},
        "position_error_settled_mm": {"median": None, "max": None},
        "traffic": None,
        "timing": {
            "wall_s": status.get("wall_s"),
            "sim_s": None,
            "speed_factor": None,
        },
        "nodes": {"slave": node_s, "master": node_m},
        "realtime": {
            role: {
                "mean_rate_hz": node.get("mean_rate_hz"),
                "late_ticks": node.get("late_ticks"),
                "bare_loop_late_ticks": node.get("bare_loop_late_ticks"),
                "bare_loop": (node.get("extra") or {}).get("bare_loop"),
                "ticks": node.get("ticks"),
                "compute_p50_us": (node.get("extra") or {}).get("compute_p50_us"),
                "compute_p99_us": (node.get("extra") or {}).get("compute_p99_us"),
                "tuning": (node.get("extra") or {}).get("tuning"),
            }
            for role, node in (("slave", node_s), ("master", node_m))
        }
        if clock == "realtime"
        else None,
        "plots": [],
        # the robot's limits (issue 17): per joint, ticks at the torque rating; ticks the
        # contact-force limiter changed the command; the largest measured contact force
        "torque_saturation_ticks": (node_s.get("extra") or {}).get("torque_saturation_ticks"),
        "joint_torque_limit_Nm": (node_s.get("extra") or {}).get("joint_torque_limit_Nm"),
        "force_limit_clamped_ticks": (node_s.get("extra") or {}).get("force_limit_clamped_ticks"),
        "f_meas_peak_N": None,
        "phantom": None,
    }
    if slave is not None and "f_meas_N" in slave and len(slave["f_meas_N"]):
        rep["f_meas_peak_N"] = float(np.max(np.linalg.norm(slave["f_meas_N"], axis=1)))
    if slave is not None and master is not None and len(slave.get("t_s", [])) > 1:
        objects = object_truths(scn)
        # realtime: the two tick counts start apart (phantom.tick_offset); the evaluation's
        # fixed shift by d_m2s compares the same pose only once the rows are re-indexed
        realtime = clock == "realtime"
        offset = tick_offset(slave, master, dt, m2s_s) if realtime else 0
        rep["tick_offset_ticks"] = offset
        ev_slave, ev_master = realign_rows(slave, master, offset)
        ev = evaluate_run(
            ev_slave,
            ev_master,
            dt_s=dt,
            delay_m2s_s=m2s_s,
            delay_s2m_s=scn.link.s2m.delay_ms / 1e3,
            objects=objects,
            stability=scn.stability,
            hold_mask=hold_mask(scn, ev_master),
            # realtime: the force error pairs each slave row with the master row whose
            # command it tracks (a stall changes the lag for a while; the median does not)
            master_rows=master_rows_tracked(ev_slave, ev_master, dt) if realtime else None,
        )
        rep.update(ev)
        sim_s = float(min(len(slave["t_s"]), len(master["t_s"])) * dt)
        rep["timing"]["sim_s"] = sim_s
        wall = status.get("wall_s") or 0.0
        rep["timing"]["speed_factor"] = sim_s / wall if wall else None
        rep["traffic"] = traffic(node_m, node_s, sim_s)
        rep["traffic"]["update_step_max_fraction"] = update_force_step(master)
        try:
            if plots:
                rep["plots"] = _plots(run_dir, ev_slave, ev_master, ev["contacts"], dt, m2s_s)
        except Exception as err:
            rep["plots_error"] = str(err)
        rep["n_contact_segments"] = len(
            object_contact_segments(slave["contact_object"], slave["f_true_N"], dt)
        )
        rep["phantom"] = phantom_figures(slave, master, dt_s=dt, delay_m2s_s=m2s_s).as_dict(
            [o["name"] for o in objects]
        )
    else:
        rep["failure"] = failure or "no telemetry was written"
        rep["outcome"] = _outcome(rep["failure"], bool(status.get("interrupted")))
    (run_dir / "report.json").write_text(json.dumps(rep, indent=2, default=_json_default))
    (run_dir / "report.md").write_text(_markdown(rep))
    return rep


def _outcome(failure: str | None, interrupted: bool) -> str:
    """completed | interrupted (Ctrl-C, SIGTERM: stopped on request) | failed."""
    if not failure:
        return "completed"
    return "interrupted" if interrupted else "failed"


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)
