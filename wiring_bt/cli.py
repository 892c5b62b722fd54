"""The ``wiring-bt`` command (DESIGN §4).

Exit status: 0 success, 1 the tree failed (robot left safe), 2 invalid input, 130
interrupted. A user mistake never prints a traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from . import __version__, signals
from .build import build_tree
from .builtins import default_registry
from .errors import TreeError, UserError
from .registry import NodeType, Param
from .runner import EXIT_USAGE, RunOptions, run_tree
from .schema import tree_schema
from .spec import display_path, load_tree
from .viz import FORMATS, dot_tree, render_graphviz, text_tree

_KIND_TITLES = {"composite": "Composites", "decorator": "Decorators", "leaf": "Leaves"}


def bundled_trees_dir() -> Path:
    """Where the trees shipped with wiring-bt are: the checkout's ``trees/``, or the copy an
    installed wheel keeps as the data package ``wiring_bt.trees``."""
    here = Path(__file__).resolve().parent
    checkout = here.parent / "trees"
    return checkout if checkout.is_dir() else here / "trees"


def resolve_tree(arg: str) -> Path:
    """A tree argument as a path; a bare name (``switchgear``) finds the bundled tree.

    Raises:
        UserError: neither a file nor a bundled tree.
    """
    path = Path(arg)
    if path.exists():
        return path
    if path.parent == Path(".") and path.suffix in ("", ".yaml"):
        bundled = bundled_trees_dir() / f"{path.stem}.yaml"
        if bundled.exists():
            return bundled
    names = ", ".join(sorted(p.stem for p in bundled_trees_dir().glob("*.yaml"))) or "none"
    raise UserError(f"{arg}: no such tree file (bundled trees: {names})")


def _out_path(text: str) -> Path:
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty path (give a directory, or leave --out out for logs/...)")
    return Path(text)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wiring-bt",
        description="Run, check and draw behaviour trees for robotic wiring.",
        epilog="Exit status: 0 success, 1 the tree failed, 2 invalid input, 130 interrupted.",
    )
    parser.add_argument("--version", action="version", version=f"wiring-bt {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", help="run a tree (simulator by default)", description="Run a tree file.")
    run.add_argument("tree", metavar="TREE", help="tree file, or the name of a bundled tree")
    run.add_argument("--backend", help="backend name (default: the tree's backend.kind, else pybullet)")
    run.add_argument("--scene", help="scene preset of the backend (default: the tree's)")
    run.add_argument("--seed", type=int, help="random seed of the world (default: the tree's, else 0)")
    run.add_argument("--gui", action="store_true", help="open the simulator's window")
    run.add_argument("--realtime", action="store_true", help="pace robot time to the wall clock")
    run.add_argument(
        "--inject",
        action="append",
        default=[],
        metavar="FAULT[:k=v,...]",
        help="inject a fault (repeatable), e.g. bad_grasp:wire=W1,attempt=1",
    )
    run.add_argument("--max-time", type=float, metavar="SECONDS", help="fail once this much robot time has passed")
    run.add_argument(
        "--out", type=_out_path, metavar="DIR", help="run directory (default: logs/<UTC time>-<tree>-s<seed>)"
    )
    run.add_argument("--quiet", action="store_true", help="print only the final line")

    validate = sub.add_parser("validate", help="check tree files before anything moves")
    validate.add_argument("trees", nargs="+", metavar="TREE")
    validate.add_argument("--backend", help="check against this backend instead of the tree's")

    show = sub.add_parser("show", help="draw a tree")
    show.add_argument("tree", metavar="TREE")
    show.add_argument("--format", choices=FORMATS, default="unicode", help="picture format (default: unicode)")
    show.add_argument(
        "-o", "--output", type=Path, metavar="FILE", help="write here (svg/png default: TREE-NAME.FORMAT)"
    )

    skills = sub.add_parser("skills", help="list node types (skills included) with their params")
    skills.add_argument("name", nargs="?", metavar="NAME")

    sub.add_parser("schema", help="print the JSON Schema of tree files")

    train = sub.add_parser(
        "train",
        help="train a learned model in the simulator and save its weights",
        description="Train a learned model on self-labelled simulated data; `wiring-bt train MODEL -h` "
        "lists its options.",
        add_help=False,
    )
    train.add_argument("model", nargs="?", metavar="MODEL", help="detector, grasp-classifier, ...")
    train.add_argument("options", nargs=argparse.REMAINDER, help="the model's options")

    campaign = sub.add_parser(
        "campaign",
        help="run many seeded episodes of a tree on Ray, with figures and a report",
        description="Run one episode per seed (as `wiring-bt run` would) on Ray: an embedded local "
        "cluster, or the one at --address. Every finished episode is appended to DIR/episodes.jsonl "
        "at once; DIR/campaign.json and DIR/report.html hold the figures. The last line printed is "
        "campaign.json on one line.",
        epilog="Exit status: 0 every seed ran (whatever its result), 1 an episode ended in ERROR "
        "(crash, limit, lost worker), 2 invalid input, 130 interrupted (--resume goes on).",
    )
    campaign.add_argument("tree", metavar="TREE", help="tree file, or the name of a bundled tree")
    campaign.add_argument(
        "--seeds", required=True, metavar="A-B", help="seeds to run: A-B inclusive, N, or a comma list"
    )
    campaign.add_argument(
        "--inject",
        action="append",
        default=[],
        metavar="FAULT[:k=v,...]",
        help="a fault for every episode (repeatable)",
    )
    campaign.add_argument("--scene", help="scene preset or scene file (default: the tree's)")
    campaign.add_argument("--backend", help="backend name (default: the tree's backend.kind, else pybullet)")
    campaign.add_argument(
        "--workers", type=int, metavar="N", help="episodes at once (default: the cores, or the cluster's CPUs)"
    )
    campaign.add_argument(
        "--address", metavar="HOST:PORT", help="join this Ray cluster (token auth, Ray 2.60) instead of an embedded one"
    )
    campaign.add_argument(
        "--out", type=_out_path, metavar="DIR", help="campaign directory (default: logs/<UTC time>-<tree>-campaign)"
    )
    campaign.add_argument(
        "--resume", action="store_true", help="go on with DIR: run only the seeds it has not recorded"
    )
    campaign.add_argument(
        "--max-time",
        type=float,
        metavar="SECONDS",
        help="wall-clock limit per episode: past it the episode's worker is stopped and the episode "
        "recorded as ERROR (unlike run's --max-time, which is robot time)",
    )

    report = sub.add_parser("report", help="rebuild a campaign's campaign.json and report.html")
    report.add_argument("dir", metavar="DIR", type=Path, help="the campaign directory (holds episodes.jsonl)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["train"] and argv[1:2] in (["-h"], ["--help"]):
        argv[1] = "help"  # `train` leaves -h to the model's own options; alone, it asks for the list
    args = _parser().parse_args(argv)
    early = signals.requested()
    if early is not None and args.command != "run":
        print(f"wiring-bt: {early.reason}", file=sys.stderr)
        return 130
    try:
        if args.command == "run":  # the runner halts, stops the robot and records on a signal
            return _COMMANDS[args.command](args)
        with signals.default_handling():
            return _COMMANDS[args.command](args)
    except TreeError as exc:
        print(str(exc), file=sys.stderr)
        count = len(exc.problems)
        print(f"{count} problem{'s' if count != 1 else ''} found", file=sys.stderr)
        return EXIT_USAGE
    except UserError as exc:
        print(f"wiring-bt: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("wiring-bt: interrupted (Ctrl-C, SIGINT)", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (`wiring-bt skills | head`): stop quietly.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


def _cmd_run(args: argparse.Namespace) -> int:
    options = RunOptions(
        backend=args.backend,
        scene=args.scene,
        seed=args.seed,
        gui=args.gui,
        realtime=args.realtime,
        inject=args.inject,
        max_time_s=args.max_time,
        out_dir=args.out,
        console=None if args.quiet else sys.stdout,
    )
    if args.seed is not None and args.seed < 0:
        raise UserError(f"--seed must be >= 0, got {args.seed}")
    result = run_tree(resolve_tree(args.tree), options)
    summary = result.summary
    line = (
        f"{result.status}  {summary['tree']}  robot time {summary['sim_time_s']:.2f} s  "
        f"wall {summary['wall_time_s']:.2f} s  {summary['ticks']} ticks"
    )
    if summary.get("reason"):
        line += f"\n  reason: {summary['reason']}"
    if summary.get("connections") and not args.quiet:
        print(connection_table(summary["connections"]))
    print(line)
    print(f"  record: {display_path(result.run_dir)}")
    if result.exit_code == EXIT_USAGE:
        print(f"wiring-bt: error: {summary.get('reason')}", file=sys.stderr)
    return result.exit_code


_TABLE_COLUMNS = (
    ("wire", "wire", "{}"),
    ("terminal", "terminal", "{}"),
    ("status", "status", "{}"),
    ("tries", "attempts", "{}"),
    ("mode", "insertion_mode", "{}"),
    ("depth mm", "depth_mm", "{:.1f}"),
    ("pull N", "pull_force_n", "{:.1f}"),
    ("pull mm", "pull_mm", "{:.2f}"),
    ("robot s", "robot_s", "{:.1f}"),
)


def connection_table(rows: list[dict]) -> str:
    """The summary's connections as a fixed-width table, the failure reasons below it."""
    cells = [[title for title, _, _ in _TABLE_COLUMNS]]
    for row in rows:
        cells.append(["-" if row.get(key) is None else form.format(row[key]) for _, key, form in _TABLE_COLUMNS])
    widths = [max(len(r[i]) for r in cells) for i in range(len(_TABLE_COLUMNS))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in cells]
    for row in rows:
        if row.get("failure_reason"):
            lines.append(f"  {row.get('wire', row.get('item', '?'))}: {row['failure_reason']}")
    return "\n".join(lines)


def _cmd_validate(args: argparse.Namespace) -> int:
    """Check every file given; report every problem of every file, then exit 2 if any."""
    problems, errors = [], []
    for arg in args.trees:
        try:
            path = resolve_tree(arg)
            spec = load_tree(path, backend_kind=args.backend)
        except TreeError as exc:
            problems.extend(exc.problems)
            continue
        except UserError as exc:
            errors.append(str(exc))
            continue
        count = sum(1 for _ in spec.reachable())
        print(f"ok  {display_path(path)}  ({count} nodes, {len(spec.subtrees)} subtrees)")
    for error in errors:
        print(f"wiring-bt: error: {error}", file=sys.stderr)
    if problems:
        raise TreeError(problems)
    return EXIT_USAGE if errors else 0


def _cmd_show(args: argparse.Namespace) -> int:
    spec = load_tree(resolve_tree(args.tree))
    tree = build_tree(spec)
    fmt = args.format
    if fmt in ("unicode", "ascii", "dot"):
        text = dot_tree(tree) if fmt == "dot" else text_tree(tree, fmt)
        if args.output:
            _write_output(args.output, text)
            print(f"wrote {display_path(args.output)}")
        else:
            sys.stdout.write(text)
        return 0
    target = args.output or Path(f"{spec.name}.{fmt}")
    render_graphviz(dot_tree(tree), fmt, target)
    print(f"wrote {display_path(target)}")
    return 0


def _write_output(path: Path, text: str) -> None:
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise UserError(f"-o {path}: cannot write it ({exc.strerror or exc})") from exc


def _describe_param(param: Param) -> str:
    bits = [param.type]
    if param.writes:
        bits.append("writes key")
    if param.reads:
        bits.append("reads key")
    if param.required:
        bits.append("required")
    elif param.default is not None and repr(param.default) != "UNSET":
        bits.append(f"default {json.dumps(param.default)}")
    if param.choices:
        bits.append("one of " + "|".join(map(str, param.choices)))
    if param.minimum is not None:
        bits.append(f">= {param.minimum:g}")
    if param.maximum is not None:
        bits.append(f"<= {param.maximum:g}")
    return ", ".join(bits)


def _print_node_type(node_type: NodeType, aliases: list[str]) -> None:
    title = node_type.name + (f" (alias {', '.join(aliases)})" if aliases else "")
    print(f"{title}  [{node_type.kind}{', needs a robot' if node_type.needs_robot else ''}]")
    print(f"  {node_type.doc}")
    if node_type.kind == "composite":
        print("  children: a list of nodes")
    if node_type.kind == "decorator":
        print("  child: one node")
    if node_type.params:
        print("  params:")
        width = max(len(p.name) for p in node_type.params)
        for param in node_type.params:
            print(f"    {param.name:<{width}}  {_describe_param(param)}")
            if param.doc:
                print(f"    {'':<{width}}  {param.doc}")
    print(f"  from: {node_type.origin}")


def _cmd_skills(args: argparse.Namespace) -> int:
    registry = default_registry()
    if args.name:
        if args.name not in registry:
            from .errors import did_you_mean

            raise UserError(f"unknown node type '{args.name}'{did_you_mean(args.name, registry.names())}")
        node_type = registry.get(args.name)
        _print_node_type(node_type, registry.aliases_of(node_type.name))
        return 0
    groups: dict[str, list[NodeType]] = {"Skills": []}
    for node_type in registry.node_types():
        title = "Skills" if node_type.origin != "wiring_bt" else _KIND_TITLES[node_type.kind]
        groups.setdefault(title, []).append(node_type)
    for title in ("Skills", "Composites", "Decorators", "Leaves"):
        print(f"{title}:")
        members = groups.get(title, [])
        if not members:
            print("  (none installed)")
        for node_type in members:
            aliases = registry.aliases_of(node_type.name)
            name = node_type.name + (f" ({', '.join(aliases)})" if aliases else "")
            print(f"  {name:<22} {node_type.doc}")
    print("\n`wiring-bt skills NAME` shows a node type's params.")
    return 0


def _trainer_parser(trainer) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=f"wiring-bt train {trainer.name}", description=trainer.doc)
    kinds = {"int": int, "float": float, "str": str}
    for option in trainer.options:
        flag = "--" + option.name.replace("_", "-")
        if option.type == "bool":
            parser.add_argument(flag, action="store_true", default=option.default, help=option.doc)
        else:
            parser.add_argument(
                flag,
                type=kinds.get(option.type, str),
                default=None if option.required else option.default,
                required=option.required,
                help=f"{option.doc} (default: {option.default})",
            )
    return parser


def _cmd_train(args: argparse.Namespace) -> int:
    registry = default_registry()
    if args.model in (None, "help"):
        print("wiring-bt train MODEL [options]\n\nmodels:")
        for trainer in registry.trainers():
            print(f"  {trainer.name:<20} {trainer.doc}")
        return 0 if args.model else EXIT_USAGE
    trainer = registry.trainer(args.model)
    options = vars(_trainer_parser(trainer).parse_args(args.options))
    for option in trainer.options:
        problem = option.check_resolved(options[option.name]) if options[option.name] is not None else None
        if problem:
            raise UserError(f"--{option.name.replace('_', '-')}: {problem}")
    figures = trainer.run(**options)
    print(json.dumps(dict(figures)))
    return 0


def _cmd_campaign(args: argparse.Namespace) -> int:
    from .campaign import Campaign, CampaignOptions, parse_seeds

    options = CampaignOptions(
        tree=resolve_tree(args.tree),
        seeds=parse_seeds(args.seeds),
        inject=args.inject,
        scene=args.scene,
        backend=args.backend,
        workers=args.workers,
        address=args.address,
        out_dir=args.out,
        resume=args.resume,
        max_time_s=args.max_time,
    )
    campaign = Campaign(options)
    skipped = len(options.seeds) - len(campaign.todo)
    if skipped:
        where = display_path(campaign.out_dir)
        print(f"resuming {where}: {skipped} seed(s) already recorded, {len(campaign.todo)} to run")
    result = campaign.run()
    print(campaign_table(result.figures))
    print(f"  record: {display_path(result.out_dir)} (report.html, campaign.json, episodes.jsonl, runs/)")
    if result.interrupted:
        print("  interrupted: `--resume` with the same flags runs the seeds not yet recorded", file=sys.stderr)
    print(json.dumps(result.figures, separators=(",", ":")))
    return result.exit_code


def campaign_table(figures: dict) -> str:
    """The headline figures of a campaign as a few readable lines."""
    from .report import rate_text

    counts = ", ".join(f"{k} {v}" for k, v in figures["status_counts"].items()) or "none"
    lines = [f"episodes {figures['episodes']}: {counts}", f"  success      {rate_text(figures['success'], 0)}"]
    if figures["connections"]["total"]:
        lines.append(f"  connections  {rate_text(figures['connections'], 0)}")
    robot = figures["robot_s_per_episode"]
    if robot["n"]:
        lines.append(f"  robot time   median {robot['median']:.1f} s, p90 {robot['p90']:.1f} s per episode")
    for r in figures["failure_reasons"][:5]:
        lines.append(f"  {r['count']:>4} x {r['reason']}")
    return "\n".join(lines)


def _cmd_report(args: argparse.Namespace) -> int:
    from .campaign_figures import EPISODES_FILE, REPORT_FILE, write_figures

    if not (args.dir / EPISODES_FILE).is_file():
        raise UserError(f"{args.dir}: no {EPISODES_FILE} here (not a campaign directory)")
    figures = write_figures(args.dir)
    print(campaign_table(figures))
    print(f"wrote {display_path(args.dir / REPORT_FILE)}")
    return 0


def _cmd_schema(args: argparse.Namespace) -> int:
    print(json.dumps(tree_schema(), indent=2))
    return 0


_COMMANDS = {
    "run": _cmd_run,
    "validate": _cmd_validate,
    "show": _cmd_show,
    "skills": _cmd_skills,
    "schema": _cmd_schema,
    "train": _cmd_train,
    "campaign": _cmd_campaign,
    "report": _cmd_report,
}


if __name__ == "__main__":  # the installed command is wiring_bt.entry (stop signals caught first)
    sys.exit(main())
