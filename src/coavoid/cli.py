"""Command line of coavoid.

``coavoid run | scenarios | validate | reproduce | compare | robustness | campaign |
summarize | animate | report``.

Exit status: 0 for a run that finished (whatever it measured), 2 for input that was
refused (one line on stderr, no traceback), 1 for an internal error (see
``docs/formats.md``, exit status).  Every ``cmd_*`` function runs one subcommand on the
parsed arguments and returns its exit status; :func:`main` turns the refusals they raise
into exit status 2.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

from coavoid._version import __version__
from coavoid.control.options import COMPARISON_KINDS
from coavoid.control.options import PLANT_ENGINES as PLANTS
from coavoid.errors import InputError, ScenarioError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def _load(name_or_path: str, sets: list[str] | None = None):  # noqa: ANN202
    from coavoid.scenarios.io import load_with_overrides

    return load_with_overrides(name_or_path, sets)


_STUDY_ENGINE_HELP = ("auto: every run on the compiled engine where it applies (RK4, the "
                      "closed-form kinds, cells of compiled chains without meshes), on the "
                      "reference simulator otherwise (default); reference: every run on the "
                      "reference simulator")


def cmd_scenarios(_args: argparse.Namespace) -> int:
    """Print the built-in scenarios, one line each: name and description.

    Args:
        _args: The parsed arguments of ``coavoid scenarios``.

    Returns:
        The exit status: 0.
    """
    from coavoid.scenarios import builtin_description, builtin_scenarios

    for name in builtin_scenarios():
        print(f"{name:28s} {builtin_description(name)}")
    return 0


def _sets(args: argparse.Namespace) -> list[str]:
    """The --set overrides, with --plant (and --controller) as the keys they stand for."""
    sets = list(args.set or [])
    if getattr(args, "controller", None) is not None:  # '' is refused by the schema
        sets.append(f"controller.kind={json.dumps(args.controller)}")
    if getattr(args, "plant", None) is not None:
        sets.append(f"plant.engine={json.dumps(args.plant)}")
    return sets


def _owned(*names: str, suffixes: tuple[str, ...] = (".png",)) -> Callable[[str], bool]:
    """Whether a name in an output directory belongs to an older output of one command.

    Used by :func:`~coavoid.output.files.staged_output` so that a rerun leaves no file
    of the older output beside the new one.
    """
    known = frozenset(names)
    return lambda name: name in known or name.endswith(suffixes)


_STUDY_FILES = ("runs", "figures", "report.md", "report.html", "summary.json")


def cmd_validate(args: argparse.Namespace) -> int:
    """Load and build a scenario without running it, and print what it holds.

    With ``controller.limits = "urdf"`` it also prints the bounded law's assumptions per
    joint and per pair (:class:`~coavoid.control.cooperative.guarantee.LimitsReport`).

    Args:
        args: The parsed arguments of ``coavoid validate``.

    Returns:
        The exit status: 0, or 2 when the bounded law's assumptions fail and
            ``safety.allow_unguaranteed`` is not set (``run`` would refuse it).

    Raises:
        ScenarioError: If the scenario is unknown, unreadable or invalid.
        InputError: If an override or the scenario's values are refused.
    """
    from coavoid.scenarios.build import build, goal_warnings

    scenario = _load(args.scenario, _sets(args))
    setup = build(scenario, check_limits=False)
    for line in goal_warnings(setup):
        print(f"coavoid: warning: {scenario.name}: {line}", file=sys.stderr)
    report = setup.limits
    if report is not None:
        for line in report.lines():
            print(line)
        failure = report.failure()
        if failure is not None and not scenario.safety.allow_unguaranteed:
            print(f"coavoid: error: {scenario.name}: controller.limits: the bounded law's "
                  f"guarantee does not hold: {failure} (set safety.allow_unguaranteed = "
                  "true to run it anyway)", file=sys.stderr)
            return 2
    print(f"{scenario.name}: valid ({setup.cell.n_arms} arms, {setup.cell.n_dof} joints, "
          f"{setup.cell.n_pairs} pairs, controller {scenario.controller.kind}, plant "
          f"{scenario.plant.engine})")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    """Run a scenario, write its results and HTML report, and print a one-line summary.

    The files are those of ``docs/formats.md`` (``metrics.json``, ``trajectory.csv``).

    Args:
        args: The parsed arguments of ``coavoid run``.

    Returns:
        The exit status: 0 whatever the run measured.

    Raises:
        ScenarioError: If the scenario is unknown, unreadable or invalid.
        InputError: If an override or the scenario's values are refused.
    """
    from coavoid.output.files import check_out_dir, write_run
    from coavoid.scenarios.build import build

    out = check_out_dir(args.out)
    scenario = _load(args.scenario, _sets(args))
    setup = build(scenario)
    if scenario.plant.engine == "mujoco":
        if args.engine == "compiled":
            raise InputError("--engine compiled runs coavoid's own plant, not the MuJoCo plant "
                             "(plant.engine = mujoco)")
        res = setup.run()
    else:
        res = setup.run(engine=args.engine)
    # the scenario as it ran: the keys the build filled in (auto gains, the default
    # deadlock handling) included, so that the file says what ran and reruns it
    m = write_run(res, out, scenario=setup.scenario.to_dict(), figures=not args.no_figures,
                  label=scenario.name)
    md = m["min_distance"]
    plant = ""
    if "plant_contacts" in m:
        pmd = m["plant_min_distance"]
        plant = (f"; MuJoCo: {m['plant_contacts']} inter-arm contacts, min distance "
                 f"{'n/a' if pmd is None else f'{pmd:.4f} m'}")
    print(f"{scenario.name} [{scenario.controller.kind}, {scenario.plant.engine}]: status "
          f"{m['status']} ({m['message']}); min distance "
          f"{'n/a' if md is None else f'{md:.4f} m'}, final error {m['final_error']:.3g} rad, "
          f"converged {m['converged']}{plant}; wrote {out}")
    _html_report(out)
    return 0


def _html_report(directory: Path, out: Path | None = None) -> Path:
    """Write the HTML report of ``directory`` and print its address as the last line."""
    from coavoid.output.html import write_report

    path = write_report(directory, out)
    print(f"report: {path.as_uri()}")
    return path


def cmd_report(args: argparse.Namespace) -> int:
    """Write the HTML report of a directory and print its address.

    Args:
        args: The parsed arguments of ``coavoid report``.

    Returns:
        The exit status: 0.
    """
    from coavoid.output.files import check_out_file

    _html_report(Path(args.dir), None if args.out is None else check_out_file(args.out))
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    """Reproduce the paper's example (``paper``) or the deadlock study (``deadlocks``).

    See ``docs/reproduction/report.md`` for the paper's claims.

    Args:
        args: The parsed arguments of ``coavoid reproduce``.

    Returns:
        The exit status: 0.

    Raises:
        InputError: If ``args.what`` is neither ``paper`` nor ``deadlocks``.
    """
    from coavoid.output.files import check_out_dir, staged_output
    from coavoid.studies.reproduce import reproduce_paper

    if args.what not in ("paper", "deadlocks"):
        raise InputError(f"unknown reproduction {args.what!r}; valid: paper, deadlocks")
    out = check_out_dir(args.out)
    with staged_output(out, _owned(*_STUDY_FILES), marker="report.md") as tmp:
        if args.what == "paper":
            from coavoid.studies.pool import default_workers

            workers = args.workers if args.workers is not None else default_workers()
            report = reproduce_paper(tmp, quick=args.quick, progress=not args.quiet,
                                     trajectories=not args.no_trajectories, workers=workers,
                                     engine=args.engine)
        else:
            from coavoid.studies.deadlocks import reproduce_deadlocks

            report = reproduce_deadlocks(tmp, quick=args.quick, progress=not args.quiet,
                                         engine=args.engine)
    print(f"wrote {out / report.relative_to(tmp)}")
    if args.what == "paper":
        _html_report(out)
    return 0


def cmd_robustness(args: argparse.Namespace) -> int:
    """Run the robustness study on the MuJoCo plant (see ``docs/mujoco.md``).

    With ``--bounded``, the bounded-torque law's threshold study instead
    (:mod:`coavoid.studies.bounded`); with ``--bounded-campaign N``, its randomized swaps
    (:mod:`coavoid.campaign.limits`).

    Args:
        args: The parsed arguments of ``coavoid robustness``.

    Returns:
        The exit status: 0.

    Raises:
        InputError: If a name of ``--scenarios`` is not a built-in scenario.
    """
    from coavoid.output.files import check_out_dir, staged_output
    from coavoid.scenarios import builtin_scenarios
    from coavoid.studies.robustness import SCENARIOS, reproduce_robustness

    if args.bounded_campaign is not None:
        from coavoid.campaign.limits import PROGRESS_LOG, reproduce_bounded_campaign

        if args.bounded_campaign < 1 or args.scenarios or args.bounded or args.quick:
            raise InputError("--bounded-campaign N: N >= 1, without --scenarios, --bounded "
                             "or --quick")
        out = check_out_dir(args.out)
        log = out / PROGRESS_LOG  # kept beside the output: a rerun resumes from it
        with staged_output(out, _owned("campaign.md", "runs.json"),
                           marker="campaign.md") as tmp:
            report = reproduce_bounded_campaign(tmp, args.bounded_campaign,
                                                progress=not args.quiet, log=log)
        print(f"wrote {out / report.relative_to(tmp)}")
        return 0
    if args.bounded:
        from coavoid.studies.bounded import reproduce_bounded

        if args.scenarios:
            raise InputError("--bounded runs paper-dual-2dof only; drop --scenarios")
        out = check_out_dir(args.out)
        with staged_output(out, _owned("bounded.md", "summary.json"),
                           marker="bounded.md") as tmp:
            report = reproduce_bounded(tmp, quick=args.quick, progress=not args.quiet)
        print(f"wrote {out / report.relative_to(tmp)}")
        return 0
    names = tuple(args.scenarios) if args.scenarios else SCENARIOS
    known = builtin_scenarios()
    for name in names:
        if name not in known:
            raise InputError(f"--scenarios: no built-in scenario {name!r}; available: "
                             f"{', '.join(known)}")
    out = check_out_dir(args.out)
    with staged_output(out, _owned(*_STUDY_FILES, "robustness.md", "robustness.csv"),
                       marker="robustness.md") as tmp:
        report = reproduce_robustness(tmp, quick=args.quick, progress=not args.quiet,
                                      scenarios=names)
    print(f"wrote {out / report.relative_to(tmp)}")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    """Run every chosen controller on every chosen scenario (see ``docs/baselines.md``).

    Args:
        args: The parsed arguments of ``coavoid compare``.

    Returns:
        The exit status: 0.

    Raises:
        InputError: If a controller kind is unknown or ``--duration`` is not > 0.
        ScenarioError: If a scenario cannot be resolved or loaded.
    """
    from coavoid.control.options import CONTROLLER_KINDS
    from coavoid.studies.compare import (
        DEFAULT_CONTROLLERS,
        compare,
        parse_controllers,
        resolve_scenarios,
    )

    if args.controllers is None:
        kinds = tuple(k for k in DEFAULT_CONTROLLERS if k in CONTROLLER_KINDS)
    else:
        kinds = parse_controllers(args.controllers)
    from coavoid.output.files import check_out_dir, staged_output

    if args.duration is not None and not args.duration > 0:
        raise InputError(f"--duration must be > 0, got {args.duration!r}")
    out = check_out_dir(args.out)
    scenarios = resolve_scenarios(args.scenarios)
    with staged_output(out, _owned(*_STUDY_FILES, "comparison.md", "comparison.csv"),
                       marker="comparison.md") as tmp:
        report = compare(scenarios, kinds, tmp, duration=args.duration,
                         progress=not args.quiet, engine=args.engine)
    print(f"wrote {out / report.relative_to(tmp)} ({len(scenarios)} scenarios x "
          f"{len(kinds)} controllers)")
    _html_report(out)
    return 0


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def cmd_campaign(args: argparse.Namespace) -> int:
    """Run (or with ``--dry-run`` count) a campaign, resuming one already started.

    See ``docs/campaigns.md``.

    Args:
        args: The parsed arguments of ``coavoid campaign``.

    Returns:
        The exit status: 0.

    Raises:
        ScenarioError: If the campaign spec is unknown or invalid.
    """
    from coavoid.campaign.runner import run_campaign
    from coavoid.campaign.spec import builtin_campaigns, load_campaign
    from coavoid.output.files import check_out_dir

    spec = load_campaign(args.spec)
    path = Path(args.spec) if Path(args.spec).is_file() else builtin_campaigns()[args.spec]
    out = check_out_dir(args.out)  # resumable: written in place, never staged
    if args.dry_run:
        from coavoid.campaign.runner import plan
        from coavoid.campaign.store import done_keys

        tasks = plan(spec)
        done = done_keys(out) if out.is_dir() else set()
        per = ", ".join(f"{c} {spec.scenarios_for(c)}" for c in spec.controllers)
        print(f"{spec.name}: {len(tasks)} runs = scenarios per controller ({per}) x "
              f"{len(spec.sweep_points())} gain point(s); "
              f"{sum(t.key in done for t in tasks)} already in {out}")
        return 0
    run = run_campaign(spec, out, scheduler=args.scheduler, workers=args.workers,
                       serial=args.serial, max_runs=args.max_runs, batch_size=args.batch_size,
                       part_size=args.part_size, progress=not args.quiet,
                       retry_errors=args.retry_errors, spec_text=path.read_text(),
                       engine=args.engine)
    rate = f"{run.throughput:.3g} runs/s" if run.new else "nothing to do"
    print(f"{spec.name}: {run.new} new runs in {run.seconds:.1f} s ({rate}, {run.backend}); "
          f"{run.done_before + run.new} of {run.total} done; wrote {out}")
    if args.summarize and run.done_before + run.new:
        from coavoid.campaign.summary import summarize

        summary = summarize(out)
        print(f"wrote {summary}")
        _html_report(summary.parent)
    return 0


def cmd_summarize(args: argparse.Namespace) -> int:
    """Summarize a campaign directory and write its HTML report.

    Args:
        args: The parsed arguments of ``coavoid summarize``.

    Returns:
        The exit status: 0.
    """
    from coavoid.campaign.summary import summarize
    from coavoid.output.files import check_out_dir

    report = summarize(Path(args.dir), None if args.out is None else check_out_dir(args.out))
    print(f"wrote {report}")
    _html_report(report.parent)
    return 0


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def cmd_animate(args: argparse.Namespace) -> int:
    """Animate a run directory (GIF, MP4 or one PNG frame).

    Args:
        args: The parsed arguments of ``coavoid animate``.

    Returns:
        The exit status: 0.

    Raises:
        InputError: If ``--dpi`` is below 10.
    """
    from coavoid.output.animate import animate_run
    from coavoid.output.files import check_out_file

    if args.dpi < 10:
        raise InputError(f"--dpi must be >= 10, got {args.dpi}")
    if args.out is not None:
        check_out_file(args.out)
    info = animate_run(args.run_dir, args.out, fps=args.fps, speed=args.speed,
                       max_frames=args.max_frames, dpi=args.dpi, at=args.at)
    if info.path.suffix.lower() == ".png":
        print(f"wrote {info.path}: 1 frame")
    else:
        print(f"wrote {info.path}: {info.frames} frames at {info.fps:g} fps, "
              f"{info.seconds:.2f} s")
    return 0


def make_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``coavoid`` and its subcommands.

    Returns:
        The parser; each subcommand sets ``func`` to its ``cmd_*`` function.
    """
    p = _Parser(prog="coavoid", description=(
        "Closed-form cooperative collision avoidance for several robot arms "
        "(Zhang, Ma, Zong, Stipanovic 2026)."))
    p.add_argument("--version", action="version", version=f"coavoid {__version__}")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)
    s = sub.add_parser("scenarios", help="list the built-in scenarios")
    s.set_defaults(func=cmd_scenarios)
    for name, func, helptext in (("run", cmd_run, "run a scenario and write its results"),
                                 ("validate", cmd_validate, "check a scenario without running")):
        s = sub.add_parser(name, help=helptext)
        s.add_argument("scenario", help="a built-in scenario name or a TOML file")
        s.add_argument("--set", action="append", metavar="KEY=VALUE",
                       help="override a scenario key, e.g. controller.mu_eps=50 (repeatable)")
        s.add_argument("--plant", choices=PLANTS,
                       help="the plant: coavoid (its own integrator, the default) or mujoco "
                       "(the independent physics check); shorthand for --set plant.engine=")
        s.add_argument("--controller", help="shorthand for --set controller.kind=KIND")
        if name == "run":
            s.add_argument("--out", required=True, help="output directory (written beside "
                           "it and moved into place; an older run's files are replaced)")
            s.add_argument("--no-figures", action="store_true", help="skip the figures")
            s.add_argument("--engine", choices=("auto", "reference", "compiled"),
                           default="auto",
                           help="auto: the compiled engine where it applies (RK4, the "
                           "closed-form kinds, cells of compiled chains without meshes), the "
                           "reference simulator otherwise (default); reference: always the "
                           "reference simulator; compiled: the compiled engine or an error")
        s.set_defaults(func=func)
    s = sub.add_parser("reproduce", help="reproduce the paper's example with all controllers "
                       "(paper), or the deadlock study of the multi-arm cells (deadlocks)")
    s.add_argument("what", help="what to reproduce: paper or deadlocks")
    s.add_argument("--out", required=True, help="output directory")
    s.add_argument("--quick", action="store_true",
                   help="fewer step sizes, shorter runs (for tests)")
    s.add_argument("--quiet", action="store_true", help="no progress lines")
    s.add_argument("--no-trajectories", action="store_true",
                   help="write only the report, figures and summary.json (no runs/)")
    s.add_argument("--workers", type=_positive_int, default=None,
                   help="worker processes for the runs of 'paper' (default: 2, at most the "
                   "CPUs; 1 runs them in this process); the report does not depend on it")
    s.add_argument("--engine", choices=("auto", "reference"), default="auto",
                   help=_STUDY_ENGINE_HELP)
    s.set_defaults(func=cmd_reproduce)
    s = sub.add_parser("robustness", help="the MuJoCo plant with model errors, disturbances, "
                       "torque limits, noise and delays: where safety and convergence stop "
                       "holding (table, CSV, figures)")
    s.add_argument("--out", required=True, help="output directory")
    s.add_argument("--quick", action="store_true",
                   help="one value per setting and 1 s runs (for tests)")
    s.add_argument("--scenarios", nargs="+", metavar="NAME",
                   help="built-in scenarios (default: paper-dual-2dof two-pandas-crossing)")
    s.add_argument("--quiet", action="store_true", help="no progress lines")
    s.add_argument("--bounded", action="store_true",
                   help="instead: the bounded-torque law's torque-limit threshold, predicted "
                   "by its theorem and measured, beside the paper's law saturated")
    s.add_argument("--bounded-campaign", type=int, metavar="N",
                   help="instead: N randomized planar swaps with drawn torque limits under "
                   "the bounded law and the others on MuJoCo (collisions, exact bounds); "
                   "a rerun resumes from OUT/progress.jsonl")
    s.set_defaults(func=cmd_robustness)
    s = sub.add_parser("compare", help="every controller on every scenario: table, CSV, figures")
    s.add_argument("scenarios", nargs="+", help="built-in names, TOML files, random-swap-SEED, "
                   "or the groups 'random-swaps' and 'comparison'")
    s.add_argument("--controllers", help="comma-separated kinds (default: "
                   f"{', '.join(COMPARISON_KINDS)}, those available)")
    s.add_argument("--out", required=True, help="output directory")
    s.add_argument("--duration", type=float, help="cap every run at this many seconds")
    s.add_argument("--quiet", action="store_true", help="no progress lines")
    s.add_argument("--engine", choices=("auto", "reference"), default="auto",
                   help=_STUDY_ENGINE_HELP)
    s.set_defaults(func=cmd_compare)
    s = sub.add_parser("campaign", help="run a campaign of randomized scenarios under several "
                       "controllers (resumable; Parquet rows in DIR/runs)")
    s.add_argument("spec", help="a campaign TOML file or a built-in campaign name")
    s.add_argument("--out", required=True, help="campaign directory (created; rerun to resume)")
    s.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on the Dask cluster of this scheduler (e.g. tcp://host:8786)")
    s.add_argument("--workers", type=_positive_int,
                   help="local worker processes (default: the number of CPUs)")
    s.add_argument("--serial", action="store_true", help="run in this process (debugging)")
    s.add_argument("--max-runs", type=_count, help="stop after this many new runs")
    s.add_argument("--batch-size", type=_positive_int, default=4,
                   help="runs per task sent to a worker (default 4)")
    s.add_argument("--part-size", type=_positive_int, default=500,
                   help="rows per Parquet part (default 500)")
    s.add_argument("--retry-errors", action="store_true",
                   help="run again the runs whose row says status 'error'")
    s.add_argument("--engine", choices=("auto", "reference"), default="auto",
                   help="auto: the compiled core for the closed-form kinds on planar "
                   "end-effector cells, the reference simulator for the rest (default); "
                   "reference: the reference simulator for every run")
    s.add_argument("--dry-run", action="store_true",
                   help="count the runs (and those already done) without running")
    s.add_argument("--summarize", action="store_true", help="run `summarize` at the end")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_campaign)
    s = sub.add_parser("animate", help="animate a run directory: the arms moving beside "
                       "the pair distances (GIF, MP4, or one PNG frame)")
    s.add_argument("run_dir", help="a directory written by `coavoid run SCENARIO --out DIR`")
    s.add_argument("--out", help="FILE.gif, FILE.mp4, or FILE.png for one frame "
                   "(default: RUN_DIR/animation.gif)")
    s.add_argument("--fps", type=_positive_int, default=25,
                   help="frames per second of the animation (default 25)")
    s.add_argument("--speed", type=_positive_float, default=1.0,
                   help="simulated seconds per second of animation (default 1: real time)")
    s.add_argument("--max-frames", type=_positive_int, default=600,
                   help="at most this many frames; a longer run plays faster (default 600)")
    s.add_argument("--dpi", type=_positive_int, default=80,
                   help="resolution of the 11 x 4.8 inch frames (default 80)")
    s.add_argument("--at", type=float, metavar="T",
                   help="for a .png: the time of the frame in s (default: closest approach)")
    s.set_defaults(func=cmd_animate)
    s = sub.add_parser("summarize", help="rates with confidence intervals, distributions and "
                       "the gain sweep's Pareto front of a campaign directory")
    s.add_argument("dir", help="a campaign directory written by `coavoid campaign`")
    s.add_argument("--out", help="where to write the report (default: DIR)")
    s.set_defaults(func=cmd_summarize)
    s = sub.add_parser("report", help="one self-contained HTML page (figures embedded) for "
                       "a run, comparison, campaign or reproduction directory")
    s.add_argument("dir", help="a directory written by coavoid run, compare, summarize or "
                   "reproduce paper")
    s.add_argument("--out", metavar="FILE.html", help="where to write it "
                   "(default: DIR/report.html)")
    s.set_defaults(func=cmd_report)
    return p


_KERNEL_COMMANDS = frozenset({"run", "validate", "reproduce", "compare", "robustness",
                              "campaign", "animate"})
"""The commands that call numba kernels (the others never compile any)."""


def main(argv: list[str] | None = None) -> int:
    """Run the command line.

    Args:
        argv: The arguments without the program name; ``None``: ``sys.argv[1:]``.

    Returns:
        The exit status: 0 done, 2 input refused (one line on stderr), 1 internal error
            (``COAVOID_DEBUG=1`` re-raises it with its traceback), 130 interrupted.
    """
    # The CLI draws figures into files only: it alone chooses matplotlib's file backend
    # (the library leaves the choice to its user; MPLBACKEND set by a user wins).
    os.environ.setdefault("MPLBACKEND", "Agg")
    parser = make_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    if args.command in _KERNEL_COMMANDS:
        from coavoid.model.compile_notice import announce_compiles

        announce_compiles()  # one line on the terminal when numba starts compiling
    try:
        return int(args.func(args))
    except ScenarioError as exc:
        src = getattr(args, "scenario", None) or getattr(args, "spec", None)
        prefix = f"{src}: " if src else ""
        print(f"coavoid: error: {prefix}{exc}".replace("\n", " "), file=sys.stderr)
        return 2
    except InputError as exc:
        print(f"coavoid: error: {exc}".replace("\n", " "), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("coavoid: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # internal error: exit 1
        if os.environ.get("COAVOID_DEBUG"):
            raise
        print(f"coavoid: internal error: {type(exc).__name__}: {exc} "
              f"(set COAVOID_DEBUG=1 for the traceback)".replace("\n", " "), file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
