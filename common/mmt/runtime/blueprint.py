"""The Rerun blueprint of a run: which views the viewer opens and what each one shows.

The first look must tell the story of a run (the scene, measured vs rendered force, the
force error against the JND, the estimates), so the layout is fixed here rather than left
to the viewer's heuristics; :func:`blueprint_queries` lets the tests check that every entity
a view shows is actually logged by the nodes. Colours and the timeline name are shared with
:mod:`mmt.runtime.viz`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, cast

from mmt.core.perception import JND_FRACTION

__all__ = [
    "AXIS_COLORS",
    "AXIS_NAMES",
    "MEASURED_COLOR",
    "PHANTOM_COLOR",
    "PHANTOM_FORCE",
    "RENDERED_COLOR",
    "TIMELINE",
    "blueprint_queries",
    "default_blueprint",
    "jnd_label",
    "query_matches",
]

TIMELINE = "sim_time"
AXIS_NAMES = ("x", "y", "z")
AXIS_COLORS = ((230, 70, 70), (70, 190, 70), (70, 120, 240))
MEASURED_COLOR = (255, 160, 0)
"""The slave's measured force (arrow and lines), orange; the master's rendered one is cyan."""
RENDERED_COLOR = (80, 200, 255)
PHANTOM_FORCE = "/eval/phantom_force_N"
"""The master's rendered |f| while the slave is in free space (issue 13), written after
the run by :mod:`mmt.scenarios.phantom_rerun`."""
PHANTOM_COLOR = (230, 30, 30)


def jnd_label() -> str:
    """``"JND 10 %"``: the legend of the JND line (from :data:`JND_FRACTION`)."""
    return f"JND {100.0 * JND_FRACTION:g} %"


def default_blueprint(scheme_views: bool = False) -> Any:
    """The first look tells the story (1920x1080): the 3D scene (arm, objects, measured and
    rendered force arrows, master handle + VE) above the delay; per-axis plots with only z
    shown (x, y one click away in the legend): measured vs rendered force, force error vs
    the JND, the estimated KV stiffness K and HC exponent n, the selected model.

    ``scheme_views``: the controller scheme logs its own scalars under ``<role>/scheme/``
    (the passivity schemes: observers, passivity-controller action, waves); they get a
    tab next to the delay (only then: every view must show something logged)."""
    import rerun as rr
    import rerun.blueprint as rrb

    z_only = [False, False, True]

    def lines(names: Sequence[str], color: Sequence[int], width: float = 1.5) -> Any:
        return rr.SeriesLines.from_fields(
            names=list(names), colors=[tuple(color)] * 3, widths=[width] * 3, visible_series=z_only
        )

    def ts(name: str, contents: Sequence[str], overrides: Mapping[str, Any] | None = None,
           y_range: tuple[float, float] | None = None) -> Any:  # fmt: skip
        # z-only views: the title names the colours, the legend (x, y, z of every series)
        # would cover the plot; the selection panel still toggles x and y
        return rrb.TimeSeriesView(
            name=name,
            origin="/",
            contents=list(contents),
            overrides=cast(Any, dict(overrides or {})),
            plot_legend=rrb.PlotLegend(corner=rrb.Corner2D.LeftTop, visible=not overrides),
            axis_y=rrb.ScalarAxis(range=y_range) if y_range is not None else None,
        )

    def per_axis(label: str) -> list[str]:
        return [f"{label} {a}" for a in AXIS_NAMES]

    scene = rrb.Spatial3DView(
        name="Scene: slave arm + objects, measured (orange) / rendered (cyan) force, master VE",
        origin="/",
        contents=[
            "+ /world/**",
            "+ /slave/panda/**",
            "- /slave/panda/collision_geometries/**",
            "+ /slave/scene/**",
            "+ /master/scene/**",
        ],
        eye_controls=rrb.EyeControls3D(
            position=(1.15, -0.55, 0.55), look_target=(0.4, 0.0, 0.28), eye_up=(0.0, 0.0, 1.0)
        ),
        line_grid=rrb.LineGrid3D(visible=True, spacing=0.1, plane=rr.components.Plane3D.XY),
    )
    forces = ts(
        "Force z [N]: slave measured (orange), master rendered (cyan), true (grey);"
        " phantom |f| in free space (red)",
        [
            "/slave/force/measured_N",
            "/master/force/rendered_N",
            "/slave/force/true_N",
            PHANTOM_FORCE,
        ],
        {
            "/slave/force/measured_N": lines(per_axis("measured"), MEASURED_COLOR, 1.5),
            "/master/force/rendered_N": lines(per_axis("rendered"), RENDERED_COLOR, 2.5),
            "/slave/force/true_N": lines(per_axis("true"), (150, 150, 150), 1.0),
            # one series (|f|), logged by the runner after the run (mmt.scenarios.phantom_rerun)
            PHANTOM_FORCE: rr.SeriesLines.from_fields(
                names=["phantom |f|"], colors=[PHANTOM_COLOR], widths=[2.0]
            ),
        },
    )
    error = ts(
        f"Force error [% of measured, in contact] vs {jnd_label()}",
        ["/master/force/error_pct", "/master/force/jnd_pct"],
        y_range=(0.0, 40.0),
    )
    stiffness = ts(
        "Estimated KV stiffness K z [N/m]",
        ["/slave/estimator/kv/K"],
        {"/slave/estimator/kv/K": lines(per_axis("K"), MEASURED_COLOR)},
    )
    exponent = ts(
        "Estimated HC exponent n z",
        ["/slave/estimator/hc/n"],
        {"/slave/estimator/hc/n": lines(per_axis("n"), (200, 120, 255))},
    )
    model = ts(
        "Model z: 0 none, 1 KV, 2 HC (orange slave estimator, cyan master VE)",
        ["/slave/estimator/model", "/master/ve/model"],
        {
            "/slave/estimator/model": lines(per_axis("estimator"), MEASURED_COLOR, 3.0),
            "/master/ve/model": lines(per_axis("VE"), RENDERED_COLOR, 1.5),
        },
        y_range=(-0.1, 2.2),
    )
    pen = ts(
        "Penetration z [m]: slave estimate (orange), master VE (cyan)",
        ["/slave/penetration_m", "/master/penetration_m"],
        {
            "/slave/penetration_m": lines(per_axis("slave"), MEASURED_COLOR),
            "/master/penetration_m": lines(per_axis("master VE"), RENDERED_COLOR),
        },
    )
    kv_b = ts(
        "KV damping B z [Ns/m]",
        ["/slave/estimator/kv/B"],
        {"/slave/estimator/kv/B": lines(per_axis("B"), MEASURED_COLOR)},
    )
    hc_k = ts(
        "HC z: ln K (violet), B/K (green)",
        ["/slave/estimator/hc/ln_K", "/slave/estimator/hc/B_over_K"],
        {
            "/slave/estimator/hc/ln_K": lines(per_axis("ln K"), (200, 120, 255)),
            "/slave/estimator/hc/B_over_K": lines(per_axis("B/K"), (120, 200, 120)),
        },
    )
    delay = ts(
        "Delay [ms]: actual vs configured (incoming)", ["/master/delay/**", "/slave/delay/**"]
    )
    timing = ts("Loop compute time [µs]", ["/master/timing/loop_us", "/slave/timing/loop_us"],
                y_range=(0.0, 3000.0))  # fmt: skip
    lower = [delay, pen, timing]
    if scheme_views:
        lower[1:1] = [
            ts(
                "Passivity: observers [J] (TDPA; ≥ 0 passive), PC action, waves",
                ["/master/scheme/**", "/slave/scheme/**"],
            ),
        ]
    layout = rrb.Horizontal(
        rrb.Vertical(scene, rrb.Tabs(*lower), row_shares=[5, 2]),
        rrb.Vertical(forces, error, model, row_shares=[3, 2, 2]),
        rrb.Vertical(stiffness, exponent, rrb.Tabs(kv_b, hc_k), row_shares=[3, 2, 2]),
        column_shares=[9, 7, 6],
    )
    return rrb.Blueprint(
        layout,
        rrb.TimePanel(timeline=TIMELINE, play_state="following", state="collapsed"),
        collapse_panels=True,
    )


def blueprint_queries(blueprint: Any = None) -> dict[str, list[str]]:
    """View name → its included entity queries (``"/a/b"`` or ``"/a/**"``; exclusions
    dropped) of ``blueprint`` (default: :func:`default_blueprint`), to check that every
    entity the blueprint shows is actually logged."""
    bp = default_blueprint() if blueprint is None else blueprint
    out: dict[str, list[str]] = {}

    def walk(node: Any) -> None:
        kids = getattr(node, "contents", None)
        if hasattr(node, "class_identifier"):  # a view
            queries = [kids] if isinstance(kids, str) else list(kids or [])
            out[str(node.name)] = [
                q.removeprefix("+").strip() for q in queries if not q.strip().startswith("-")
            ]
            return
        for child in kids or []:
            walk(child)

    walk(bp.root_container)
    return out


def query_matches(query: str, entity: str) -> bool:
    """Whether an entity path matches a blueprint query (exact, or a ``/**`` subtree)."""
    if query.endswith("/**"):
        base = query[: -len("/**")]
        return entity == base or entity.startswith(base + "/")
    return entity == query
