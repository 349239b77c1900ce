"""Fault matrix: run the two-process system under link faults, peer deaths and a rogue
publisher, measure what the safety behaviour promises, print a table.

    python -m mmt.scenarios.faults [--out DIR] [--cases a,b,...] [--jobs 2] [--json FILE]

Every case runs the real processes (``mmt run`` or ``mmt slave`` + ``mmt master`` by hand)
on a short scenario: approach the steel plate, press to 10 N, hold (contact from ≈ 1.8 s).
Link faults run in lockstep (deterministic); peer deaths (SIGKILL) in realtime, followed by
a restart of the killed process that must re-join.

Figures per case (from ``telemetry_<role>.npz`` / ``node_<role>.json``):

- ``detect_ms``: link-loss detection time: from the first silent tick (the one after the
  last tick that delivered a message) to the first tick with ``link_up`` False, worst side.
  Lockstep: in ticks. Realtime: in wall time, the node's ``silence_s`` at the detecting
  tick minus the message period (after a stall the clock catches up with back-to-back
  ticks, so a tick count is not wall time there).
- ``step_N`` / ``step_pct``: the largest per-tick change of the master's rendered force
  during the fade-out, in N and in % of the force before that tick; ``jnd_ratio``:
  largest step / (10 % · |f| + 0.05 N); ≤ 1 means below the JND. The fade-out is the
  link-down ticks after the first one: the first down tick's force is still the render of
  the last link-up motion (the fade gain and the brake act from the next tick on).
- ``drift_mm``: largest distance of the slave's tool tip from where it was when the hold
  began, during the hold; ``hold_f_N``: largest contact force during the hold.
- ``rejected``: messages/frames dropped on input, both nodes (invalid, foreign, hellos).
- ``stable``: everything finite and the contact force below the slave's limit (80 N);
  the report's contact-oscillation verdict (lockstep runs) is a note.
- ``phantom_N`` / ``phantom_Ns``: the largest force and the force-time integral the master
  rendered while the slave was in free space; ``false_decl`` (``false_long``): the slave
  estimator's false contact declarations (those > 20 ms); ``latency_ms``: the slowest
  detection of a true contact (:mod:`mmt.scenarios.phantom`). Kill cases: the first pair of
  processes (the killed one's telemetry up to its last checkpoint).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mmt.core.perception import jnd_N
from mmt.runtime.telemetry import load_telemetry
from mmt.scenarios.phantom import phantom_figures, sweep_point_figures
from mmt.transport.ports import free_tcp_port

DETECT_LIMIT_MS = 100.0
MAX_CONTACT_FORCE_N = 80.0
CUT = (2.5, 3.0)


def scenario_toml(
    name: str,
    *,
    hold_s: float = 1.8,
    m2s: dict[str, Any] | None = None,
    s2m: dict[str, Any] | None = None,
    seed: int = 2,
) -> str:
    """A compact steel-plate press (≈ 1.8 s to contact, then ``hold_s`` at 10 N)."""

    def table(d: dict[str, Any]) -> str:
        def val(v: Any) -> str:
            if isinstance(v, bool):
                return "true" if v else "false"
            if isinstance(v, str):
                return f'"{v}"'
            if isinstance(v, list | tuple):
                return "[" + ", ".join(val(x) for x in v) + "]"
            return repr(v)

        return "".join(f"{k} = {val(v)}\n" for k, v in d.items())

    return (
        f'name = "{name}"\ndescription = "fault matrix case"\ncontroller = "mmt"\n'
        f"seed = {seed}\nduration_s = {2.2 + hold_s}\n\n"
        f"[link.m2s]\n{table(m2s or {})}\n[link.s2m]\n{table(s2m or {})}\n"
        '[[master.operator.segments]]\nkind = "move"\nduration_s = 1.0\n'
        "target_m = [0.45, 0.15, 0.215]\n\n"
        '[[master.operator.segments]]\nkind = "press"\nspeed_m_per_s = 0.02\n'
        "duration_s = 1.2\nforce_N = 10.0\n\n"
        f'[[master.operator.segments]]\nkind = "hold"\nduration_s = {hold_s}\nforce_N = 10.0\n'
    )


@dataclass(frozen=True)
class Case:
    name: str
    kind: str = "link"  # link | kill_slave | kill_master | rogue
    m2s: dict[str, Any] = field(default_factory=dict)
    s2m: dict[str, Any] = field(default_factory=dict)
    expect_loss: bool = False  # a link-down period is expected (cut, kill)


def _both(**kw: Any) -> dict[str, Any]:
    return {"m2s": dict(kw), "s2m": dict(kw)}


CASES: dict[str, Case] = {
    c.name: c
    for c in [
        Case("loss_0", **_both()),
        Case("loss_10", **_both(loss=0.1)),
        Case("loss_30", **_both(loss=0.3)),
        Case("burst_10x5", **_both(loss=0.1, loss_burst_mean=5.0)),
        Case("jitter_5+10", **_both(delay_ms=5.0, jitter_ms=10.0)),
        Case("reorder", **_both(delay_ms=5.0, jitter_ms=10.0, reorder=True)),
        Case("duplicate_20", **_both(duplicate=0.2)),
        Case("cut_both", expect_loss=True, **_both(cuts=[list(CUT)])),
        Case("cut_m2s", expect_loss=True, m2s={"cuts": [list(CUT)]}),
        Case(
            "cut_s2m_20ms",
            expect_loss=True,
            m2s={"delay_ms": 20.0},
            s2m={"delay_ms": 20.0, "cuts": [list(CUT)]},
        ),
        Case("kill_slave", kind="kill_slave", expect_loss=True),
        Case("kill_master", kind="kill_master", expect_loss=True),
        Case("rogue", kind="rogue"),
    ]
}
QUICK = ("loss_0", "loss_30", "burst_10x5", "reorder", "cut_both", "kill_slave", "rogue")


@dataclass
class Figures:
    case: str
    ok: bool = False
    outcome: str = ""
    detect_ms: float = math.nan
    step_N: float = math.nan
    step_pct: float = math.nan
    jnd_ratio: float = math.nan
    drift_mm: float = math.nan
    hold_f_N: float = math.nan
    max_f_N: float = math.nan  # the slave's largest measured |f| (a restarted one's, for kills)
    rejected: int = 0
    link_down_events: int = 0
    resumed: bool | None = None
    stable: bool = False
    report_stable: bool | None = None
    phantom_N: float = math.nan
    phantom_Ns: float = math.nan
    false_decl: int = -1
    false_long: int = -1
    false_longest_ms: float = math.nan
    latency_ms: float = math.nan  # slowest true-contact detection (nan: none, or missed)
    undetected: int = 0
    notes: list[str] = field(default_factory=list)


def _mmt(*args: str) -> list[str]:
    return [sys.executable, "-m", "mmt.cli", *args]


def _env() -> dict[str, str]:
    return dict(os.environ, RERUN_ANALYTICS="false", PYTHONUNBUFFERED="1")


@contextlib.contextmanager
def _procs() -> Iterator[list[subprocess.Popen[bytes]]]:
    procs: list[subprocess.Popen[bytes]] = []
    try:
        yield procs
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(8)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)


def start_node(
    role: str,
    scenario: Path,
    run_dir: Path,
    *,
    session: str,
    port: int,
    clock: str,
    peer_timeout_s: float = 20.0,
) -> subprocess.Popen[bytes]:
    """``mmt slave`` / ``mmt master`` by hand (log in ``run_dir/<role>.log``)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    ep = ["--listen" if role == "slave" else "--connect", f"tcp/127.0.0.1:{port}"]
    args = _mmt(
        role, "--scenario", str(scenario), "--session", session, "--clock", clock,
        "--run-dir", str(run_dir), "--rerun", "off", "--peer-timeout", str(peer_timeout_s),
        *ep,
    )  # fmt: skip
    log = open(run_dir / f"{role}.log", "ab")
    try:
        return subprocess.Popen(
            args, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=_env(),
        )  # fmt: skip
    finally:
        log.close()


def wait_for_log(path: Path, text: str, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        with contextlib.suppress(OSError):
            if text in path.read_text(errors="replace"):
                return True
        time.sleep(0.02)
    return False


# ----------------------------------------------------------------------------- analysis
def _load(run_dir: Path, role: str) -> dict[str, np.ndarray] | None:
    p = run_dir / f"telemetry_{role}.npz"
    if not p.is_file():
        return None
    with np.load(p) as z:
        return {k: z[k] for k in z.files}


def _node(run_dir: Path, role: str) -> dict[str, Any]:
    try:
        data: dict[str, Any] = json.loads((run_dir / f"node_{role}.json").read_text())
        return data
    except (OSError, ValueError):
        return {}


def down_intervals(up: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index ranges where ``up`` is False after it was True once."""
    out: list[tuple[int, int]] = []
    seen_up = False
    start = -1
    for i, u in enumerate(up.tolist()):
        if u:
            if start >= 0:
                out.append((start, i))
                start = -1
            seen_up = True
        elif seen_up and start < 0:
            start = i
    if start >= 0:
        out.append((start, len(up)))
    return out


def detection_ms(tel: dict[str, np.ndarray], dt_s: float = 0.001) -> list[float]:
    """Per link-down interval: time from the first silent tick to ``link_up`` False.

    Realtime telemetry (``silence_s``): the wall time since the last message arrived when
    the loss was declared, minus dt (the next message was due dt after the last one);
    lockstep: ticks · dt."""
    out = []
    rx = tel["rx_n"]
    silence = tel.get("silence_s")
    for a, _b in down_intervals(tel["link_up"]):
        if silence is not None:
            out.append((float(silence[a]) - dt_s) * 1e3)
            continue
        heard = np.nonzero(rx[:a] > 0)[0]
        if heard.size:
            out.append((a - (int(heard[-1]) + 1)) * dt_s * 1e3)
    return out


def down_wall_s(tel: dict[str, np.ndarray], a: int, b: int, dt_s: float = 0.001) -> float:
    """Duration of the link-down ticks [a, b): wall time (realtime) or ticks · dt."""
    wall = tel.get("wall_s")
    if wall is None:
        return (b - a) * dt_s
    return float(wall[b - 1]) - float(wall[a]) + dt_s


def fade_steps(master: dict[str, np.ndarray]) -> tuple[float, float, float]:
    """(max step N, its % of the force before, max step / JND bound) over the fade-outs.

    Down interval [a, b): the steps f[k] − f[k−1] for a < k < b. f[a] is rendered at the
    pose the last link-up tick moved the handle to, with fade gain 1 (link-up dynamics,
    e.g. a stiff contact); the fade and the brake shape every step after it."""
    f = master["f_ve_N"]
    step_n = pct = ratio = 0.0
    for a, b in down_intervals(master["link_up"]):
        for k in range(a + 1, b):
            d = float(np.linalg.norm(f[k] - f[k - 1]))
            mag = float(np.linalg.norm(f[k - 1]))
            step_n = max(step_n, d)
            if mag > 0.5:
                pct = max(pct, 100.0 * d / mag)
            ratio = max(ratio, d / jnd_N(mag))
    return step_n, pct, ratio


def hold_drift(slave: dict[str, np.ndarray]) -> tuple[float, float]:
    """(max drift mm, max |f| N) while the slave holds."""
    hold = slave["holding"].astype(bool)
    p = slave["p_tip_m"]
    f = np.linalg.norm(slave["f_meas_N"], axis=1)
    drift = fmax = 0.0
    i = 0
    n = len(hold)
    while i < n:
        if hold[i]:
            j = i
            while j < n and hold[j]:
                j += 1
            drift = max(drift, float(np.max(np.linalg.norm(p[i:j] - p[i], axis=1))) * 1e3)
            fmax = max(fmax, float(np.max(f[i:j])))
            i = j
        else:
            i += 1
    return drift, fmax


#: columns that are NaN by design: before the first message, or for a scheme without a
#: passivity observer / controller (docs/telemetry.md)
NAN_BY_DESIGN = ("est_age_s", "cmd_age_s", "delay_s2m_ms", "scheme_observer_J", "scheme_pc")


def _finite(tel: dict[str, np.ndarray]) -> bool:
    return all(
        bool(np.all(np.isfinite(v)))
        for k, v in tel.items()
        if v.dtype.kind == "f" and k not in NAN_BY_DESIGN
    )


def phantom_into(fig: Figures, case: Case, master_dir: Path, slave_dir: Path) -> None:
    """The phantom figures of the master in ``master_dir`` and the slave in ``slave_dir``
    (same process pair: their ticks are aligned)."""
    m = load_telemetry(master_dir / "telemetry_master.npz")
    s = load_telemetry(slave_dir / "telemetry_slave.npz")
    if m is None or s is None or len(s.get("t_s", ())) < 2:
        return
    d_m2s = float(case.m2s.get("delay_ms", 0.0)) / 1e3
    ph = sweep_point_figures(phantom_figures(s, m, dt_s=0.001, delay_m2s_s=d_m2s).as_dict())
    fig.phantom_N, fig.phantom_Ns = ph["phantom_max_N"], ph["phantom_impulse_Ns"]
    fig.false_decl, fig.false_long = ph["false_contacts"], ph["false_contacts_over_20ms"]
    fig.false_longest_ms = ph["false_contact_longest_ms"]
    lat = ph["detection_latency_max_ms"]
    fig.latency_ms = math.nan if lat is None else float(lat)
    fig.undetected = ph["contacts_undetected"]


def analyse(case: Case, fig: Figures, master_dir: Path, slave_dir: Path) -> Figures:
    """Fill ``fig`` from the run folders of the two sides (the survivor's for kills)."""
    m, s = _load(master_dir, "master"), _load(slave_dir, "slave")
    if m is None or s is None or "rx_n" not in m or "rx_n" not in s:
        if m is not None and "rx_n" in m:  # only the master's side: its fade-out
            fig.step_N, fig.step_pct, fig.jnd_ratio = fade_steps(m)
        fig.notes.append("telemetry missing")
        return fig
    phantom_into(fig, case, master_dir, slave_dir)
    det = detection_ms(m) + detection_ms(s)
    fig.detect_ms = max(det) if det else math.nan
    fig.link_down_events = len(down_intervals(m["link_up"])) + len(down_intervals(s["link_up"]))
    fig.step_N, fig.step_pct, fig.jnd_ratio = fade_steps(m)
    if s["holding"].any():
        fig.drift_mm, fig.hold_f_N = hold_drift(s)
    nodes = [_node(master_dir, "master"), _node(slave_dir, "slave")]
    fig.rejected = int(sum(int(n.get("rejected", 0)) for n in nodes))
    fig.max_f_N = fmax = float(np.max(np.linalg.norm(s["f_meas_N"], axis=1)))
    fig.stable = _finite(m) and _finite(s) and fmax < MAX_CONTACT_FORCE_N
    if not fig.stable:
        fig.notes.append(f"max slave force {fmax:.1f} N")
    # resumed: link up again on both sides after the last loss, and the slave tracks
    if case.expect_loss:
        tail_m, tail_s = m["link_up"][-200:], s["link_up"][-200:]
        fig.resumed = bool(tail_m.all() and tail_s.all())
    return fig


# ----------------------------------------------------------------------------- runners
def run_link_case(case: Case, out: Path) -> Figures:
    """Lockstep ``mmt run`` of the case's scenario."""
    fig = Figures(case.name)
    out.mkdir(parents=True, exist_ok=True)
    scn = out / f"{case.name}.toml"
    scn.write_text(scenario_toml(case.name, m2s=case.m2s, s2m=case.s2m))
    run = out / "run"
    r = subprocess.run(
        _mmt("run", str(scn), "--rerun", "off", "--out", str(run)),
        capture_output=True,
        env=_env(),
        timeout=300,
    )
    rep: dict[str, Any] = {}
    with contextlib.suppress(OSError, ValueError):
        rep = json.loads((run / "report.json").read_text())
    fig.outcome = str(rep.get("outcome", f"exit {r.returncode}"))
    analyse(case, fig, run, run)
    if rep.get("stable") is False:  # the report's oscillation verdict on the contact
        fig.report_stable = False
        fig.notes.append("report: contact oscillates")
    fig.ok = r.returncode == 0 and fig.outcome == "completed"
    return fig


def run_kill_case(case: Case, out: Path) -> Figures:
    """Realtime nodes by hand; SIGKILL one in contact, restart it, let it re-join."""
    fig = Figures(case.name)
    victim = "slave" if case.kind == "kill_slave" else "master"
    survivor = "master" if victim == "slave" else "slave"
    out.mkdir(parents=True, exist_ok=True)
    scn = out / f"{case.name}.toml"
    # long enough for the restarted process to re-join before the survivor's script ends:
    # its start-up (imports, models) took 1.3-3.6 s at load 1-5 and once 6.8 s at load 4-7,
    # after which it found the slave's session already closed (hold 8 s: the survivor ended
    # 7.5 s after the kill; 4 of 16 kill_master runs at load 4-12 missed it so)
    scn.write_text(scenario_toml(case.name, hold_s=12.0))
    port, session = free_tcp_port(), f"fm-{os.getpid()}-{case.name}"
    first, second = out / "first", out / "restarted"
    with _procs() as procs:
        kw: dict[str, Any] = dict(session=session, port=port, clock="realtime")
        procs.append(start_node("slave", scn, first, peer_timeout_s=10, **kw))
        procs.append(start_node("master", scn, first, peer_timeout_s=10, **kw))
        if not wait_for_log(first / "master.log", "connected", 60):
            fig.notes.append("no handshake")
            return fig
        time.sleep(2.6)  # in contact (≈ 1.8 s), pressing
        victim_proc = procs[0] if victim == "slave" else procs[1]
        victim_proc.send_signal(signal.SIGKILL)
        victim_proc.wait(5)
        time.sleep(1.2)  # the survivor holds / fades and says the peer is gone
        procs.append(start_node(victim, scn, second, peer_timeout_s=2, **kw))
        survivor_proc = procs[1] if victim == "slave" else procs[0]
        try:
            survivor_proc.wait(30)
        except subprocess.TimeoutExpired:
            fig.notes.append("survivor did not finish")
        procs[2].send_signal(signal.SIGINT)
        procs[2].wait(10)
    surv_log = (first / f"{survivor}.log").read_text(errors="replace")
    if f"{victim} gone" not in surv_log:
        fig.notes.append("survivor did not report the peer gone")
    node_s = _node(first, survivor)
    fig.outcome = f"{survivor}: {node_s.get('outcome')}"
    rejoins = int(node_s.get("link_stats", {}).get("rejoins", 0))
    if victim == "slave":
        analyse(case, fig, first, second)
        m = _load(first, "master")
        # detection/fade are the survivor's (master); drift: the restarted slave is new
        fig.drift_mm = fig.hold_f_N = math.nan
        if m is not None:
            d = detection_ms(m)
            fig.detect_ms = d[0] if d else math.nan
    else:
        analyse(case, fig, second, first)
        s = _load(first, "slave")
        fig.step_N = fig.step_pct = fig.jnd_ratio = math.nan  # the master died: no fade
        if s is not None:
            d = detection_ms(s)
            fig.detect_ms = d[0] if d else math.nan
    phantom_into(fig, case, first, first)  # the pair whose ticks align
    new = _load(second, victim)
    resumed = rejoins >= 1 and new is not None and bool(new["link_up"].any())
    fig.resumed = resumed
    if not resumed:
        fig.notes.append(f"rejoins={rejoins}")
    # the survivor's part; ``resumed`` (the re-join) is its own column
    fig.ok = node_s.get("outcome") in ("completed", "peer_lost") and not math.isnan(fig.detect_ms)
    return fig


def _run_pair(
    scn: Path, run_dir: Path, *, rogue_s: float = 0.0, timeout_s: float = 120.0
) -> tuple[int, int]:
    port, session = free_tcp_port(), f"fm-{os.getpid()}-{run_dir.name}"
    kw: dict[str, Any] = dict(session=session, port=port, clock="lockstep")
    with _procs() as procs:
        procs.append(start_node("slave", scn, run_dir, **kw))
        if rogue_s > 0:
            procs.append(
                subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "mmt.scenarios.rogue",
                        "--port",
                        str(port),
                        "--session",
                        session,
                        "--duration-s",
                        str(rogue_s),
                    ],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                    env=_env(),
                )
            )
        procs.append(start_node("master", scn, run_dir, **kw))
        rc = [procs[0].wait(timeout_s), procs[-1].wait(timeout_s)]
    return rc[0], rc[1]


def run_rogue_case(case: Case, out: Path) -> Figures:
    """Lockstep pair with a rogue publisher on its key space vs the same pair without."""
    fig = Figures(case.name)
    out.mkdir(parents=True, exist_ok=True)
    scn = out / f"{case.name}.toml"
    scn.write_text(scenario_toml(case.name))
    ref, dirty = out / "reference", out / "with_rogue"
    with ThreadPoolExecutor(2) as ex:
        f1 = ex.submit(_run_pair, scn, ref)
        f2 = ex.submit(_run_pair, scn, dirty, rogue_s=12.0)
        rc_ref, rc = f1.result(), f2.result()
    analyse(case, fig, dirty, dirty)
    fig.outcome = f"exit {rc[0]}/{rc[1]} (reference {rc_ref[0]}/{rc_ref[1]})"
    a, b = _load(ref, "slave"), _load(dirty, "slave")
    am, bm = _load(ref, "master"), _load(dirty, "master")
    diff = math.nan
    if a is not None and b is not None and am is not None and bm is not None:
        n = min(len(a["t_s"]), len(b["t_s"]))
        diff = 1e3 * max(
            float(np.max(np.abs(a["p_tip_m"][:n] - b["p_tip_m"][:n]))),
            float(np.max(np.abs(am["p_handle_m"][:n] - bm["p_handle_m"][:n]))),
        )
    fig.notes.append(f"motion diff vs reference {diff:.3g} mm")
    fig.drift_mm = math.nan
    fig.ok = rc == (0, 0) and rc_ref == (0, 0) and fig.rejected > 0 and diff <= 1e-3
    return fig


def run_case(name: str, out: Path) -> Figures:
    case = CASES[name]
    d = out / name
    try:
        if case.kind == "link":
            return run_link_case(case, d)
        if case.kind in ("kill_slave", "kill_master"):
            return run_kill_case(case, d)
        return run_rogue_case(case, d)
    except Exception as err:  # a broken case is a failed row, not a broken matrix
        return Figures(name, notes=[f"error: {type(err).__name__}: {err}"])


def run_matrix(names: Sequence[str], out: Path, jobs: int = 1) -> list[Figures]:
    # realtime cases need the CPU to themselves (late ticks); lockstep ones can share
    rt = [n for n in names if CASES[n].kind.startswith("kill")]
    rest = [n for n in names if n not in rt]
    with ThreadPoolExecutor(max(1, jobs)) as ex:
        figs = dict(zip(rest, ex.map(lambda n: run_case(n, out), rest), strict=True))
    for n in rt:
        figs[n] = run_case(n, out)
    return [figs[n] for n in names]


def _fmt(v: Any, nd: int = 1) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    if isinstance(v, float):
        return "-" if math.isnan(v) else f"{v:.{nd}f}"
    return str(v)


def table(figs: Sequence[Figures]) -> str:
    head = (
        "| case | ok | detect ms | fade step N | step % | step/JND | hold drift mm | "
        "hold |f| N | max |f| N | rejected | resumed | stable | phantom N | phantom N·s | "
        "false decl. | > 20 ms | longest ms | latency ms | notes |"
    )
    lines = [head, "|" + "---|" * 19]
    for f in figs:
        lines.append(
            f"| {f.case} | {_fmt(f.ok)} | {_fmt(f.detect_ms, 0)} | {_fmt(f.step_N, 3)} | "
            f"{_fmt(f.step_pct)} | {_fmt(f.jnd_ratio, 2)} | {_fmt(f.drift_mm, 3)} | "
            f"{_fmt(f.hold_f_N)} | {_fmt(f.max_f_N)} | {f.rejected} | {_fmt(f.resumed)} | "
            f"{_fmt(f.stable)} | {_fmt(f.phantom_N, 2)} | {_fmt(f.phantom_Ns, 3)} | "
            f"{_fmt(f.false_decl if f.false_decl >= 0 else None)} | "
            f"{_fmt(f.false_long if f.false_long >= 0 else None)} | "
            f"{_fmt(f.false_longest_ms, 0)} | "
            f"{_fmt(f.latency_ms, 0)}{f' ({f.undetected} missed)' if f.undetected else ''} | "
            f"{'; '.join(f.notes)} |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="runs/fault_matrix")
    ap.add_argument("--cases", default="all", help="comma-separated, 'all' or 'quick'")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    if a.cases == "all":
        names = list(CASES)
    elif a.cases == "quick":
        names = list(QUICK)
    else:
        names = [c.strip() for c in a.cases.split(",") if c.strip()]
    bad = [n for n in names if n not in CASES]
    if bad:
        print(f"fault_matrix: unknown case(s) {bad}; known: {', '.join(CASES)}", file=sys.stderr)
        return 2
    figs = run_matrix(names, Path(a.out), a.jobs)
    print(table(figs))
    if a.json:
        Path(a.json).write_text(json.dumps([asdict(f) for f in figs], indent=2))
    return 0 if all(f.ok for f in figs) else 1


if __name__ == "__main__":
    raise SystemExit(main())
