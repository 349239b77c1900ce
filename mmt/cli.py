"""The ``mmt`` console command.

Subcommands::

    mmt estimate LOG.csv [--out result.json] [--params params.csv]
    mmt slave  [--scenario S] [--listen EP] ...      one process, realtime by default
    mmt master [--scenario S] [--connect EP] ...     one process, realtime by default
    mmt run SCENARIO [--out DIR] [--controller C] [--delay-ms M2S[,S2M]] [--seed N]
                     [--clock lockstep|realtime] [--duration S] [--rerun MODE]
    mmt sweep SCENARIO [--out DIR] [--jobs N] [--ray [ADDRESS]] [--resume] [--full-grid] [--record]
    mmt certs DIR [--host H] [--add NAME]           CA + certificates for --tls DIR
    mmt demo                                         paper_session, live viewer, report
    mmt scenarios                                    list registered scenarios

A user mistake (bad file, bad value) prints one line on stderr and exits with 2;
Ctrl-C exits with 130.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from mmt import schemes
from mmt.core.errors import MmtError
from mmt.runtime.argparser import OneLineArgumentParser

__all__ = ["main"]


def _add_common_run_options(p: argparse.ArgumentParser, *, default_clock: str) -> None:
    p.add_argument(
        "--controller",
        choices=schemes.names(),
        default=None,
        help="teleoperation controller (default: the scenario's)",
    )
    p.add_argument(
        "--delay-ms",
        default=None,
        metavar="M2S[,S2M]",
        help="constant one-way delays in ms (one value: both directions)",
    )
    p.add_argument("--seed", type=int, default=None, help="random seed (default: scenario's)")
    p.add_argument(
        "--clock",
        choices=["lockstep", "realtime"],
        default=default_clock,
        help=f"lockstep (simulated time, deterministic) or realtime (default {default_clock})",
    )
    p.add_argument("--duration", type=float, default=None, metavar="S", help="run length [s]")
    p.add_argument(
        "--rerun",
        nargs="+",
        default=None,
        metavar="MODE",
        help="spawn | connect URL | save [FILE] | off (default: spawn where a display exists)",
    )


def _add_tls_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--tls",
        default=None,
        metavar="DIR",
        help="mutual TLS and access control with the certificates of `mmt certs DIR`",
    )


def _add_node_options(p: argparse.ArgumentParser, role: str) -> None:
    p.add_argument("--scenario", default="paper_session", help="registered name or file")
    p.add_argument("--session", default="default", help="Zenoh key prefix mmt/<session>/...")
    if role == "slave":
        p.add_argument(
            "--listen",
            action="append",
            default=None,
            metavar="ENDPOINT",
            help="Zenoh endpoint to listen on (default tcp/127.0.0.1:7447)",
        )
    else:
        p.add_argument(
            "--connect",
            action="append",
            default=None,
            metavar="ENDPOINT",
            help="Zenoh endpoint of the slave (default tcp/127.0.0.1:7447)",
        )
    p.add_argument("--zenoh-config", default=None, metavar="FILE", help="Zenoh config file")
    _add_tls_option(p)
    p.add_argument(
        "--multicast", action="store_true", help="enable Zenoh multicast scouting (off by default)"
    )
    p.add_argument("--run-dir", default=None, metavar="DIR", help="where telemetry is written")
    p.add_argument("--recording-id", default=None, help="shared Rerun recording id")
    p.add_argument(
        "--peer-timeout",
        type=float,
        default=30.0,
        metavar="S",
        help="give up when the peer is silent this long (wall time)",
    )
    if role == "master":
        p.add_argument(
            "--operator",
            choices=["scripted", "keyboard"],
            default="scripted",
            help="simulated human following the scenario's script, or the keyboard",
        )
    _add_common_run_options(p, default_clock="realtime")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineArgumentParser(
        prog="mmt",
        description="Model-mediated teleoperation with hybrid environment estimation.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    est = sub.add_parser("estimate", help="identify materials from a logged CSV", add_help=False)
    est.add_argument("rest", nargs=argparse.REMAINDER)

    for role in ("slave", "master"):
        _add_node_options(sub.add_parser(role, help=f"run the {role} process"), role)

    run = sub.add_parser("run", help="run a scenario: slave and master as two processes")
    run.add_argument("scenario", help="registered name or path to a scenario TOML file")
    run.add_argument("--out", default=None, metavar="DIR", help="run folder (default runs/...)")
    _add_common_run_options(run, default_clock="lockstep")
    _add_tls_option(run)

    sweep = sub.add_parser("sweep", help="run a scenario's sweep grid")
    sweep.add_argument("scenario", help="registered name or path (e.g. delay_sweep)")
    sweep.add_argument("--out", default=None, metavar="DIR")
    sweep.add_argument("--jobs", type=int, default=2, help="runs in parallel (default 2)")
    sweep.add_argument(
        "--ray",
        nargs="?",
        const="",
        default=None,
        metavar="ADDRESS",
        help="run the points as Ray tasks: alone, on a local Ray instance (--jobs points at"
        " a time); with ADDRESS (host:port of a head), on that cluster (docs/cluster.md)",
    )
    sweep.add_argument(
        "--resume",
        action="store_true",
        help="finish the sweep in --out DIR: points complete there are kept, the rest run",
    )
    sweep.add_argument(
        "--full-grid",
        action="store_true",
        help="every controller at every round trip and script (drops the grid's reduction)",
    )
    sweep.add_argument(
        "--record",
        action="store_true",
        help="save each point's Rerun recording and report plots (off: figures only)",
    )
    _add_tls_option(sweep)

    from mmt.certs import add_certs_parser

    add_certs_parser(sub)

    demo = sub.add_parser("demo", help="paper_session with a live viewer, then the report")
    demo.add_argument("--out", default=None, metavar="DIR")
    _add_common_run_options(demo, default_clock="realtime")

    sub.add_parser("scenarios", help="list registered scenarios")
    return parser


def _dispatch(argv: Sequence[str]) -> int:
    argv = list(argv)
    if argv and argv[0] == "estimate":
        from mmt.estimate import run_estimate

        return run_estimate(argv[1:])
    args = build_parser().parse_args(argv)
    if args.command in ("slave", "master"):
        from mmt.scenarios.nodes import run_node

        return run_node(args.command, args)
    if args.command in ("run", "demo"):
        from mmt.scenarios.runner import run_from_args

        return run_from_args(args)
    if args.command == "sweep":
        from mmt.scenarios.sweep import sweep_from_args

        return sweep_from_args(args)
    if args.command == "certs":
        from mmt.certs import run_certs

        return run_certs(args)
    if args.command == "scenarios":
        from mmt.scenarios.registry import describe_all

        print(describe_all())
        return 0
    raise AssertionError(args.command)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``mmt`` command; returns the process exit code."""
    try:
        return _dispatch(sys.argv[1:] if argv is None else argv)
    except MmtError as err:
        print(f"mmt: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("mmt: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
