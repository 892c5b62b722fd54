"""The tick loop (DESIGN §6): robot-time clock, backend stepping, halting, safe stop and
the run record.

Each tick: tick the tree once, then ``backend.step(period)``. Robot time is ticks × period,
so a run is exact and independent of the wall clock (``--realtime`` only paces it). On
Ctrl-C, SIGTERM or SIGHUP (:mod:`wiring_bt.signals`) the loop finishes the current tick,
halts every RUNNING node, stops the robot safely and writes the complete record, the signal
named in the reason; exit status 130.
"""

from __future__ import annotations

import functools
import math
import sys
import time
import traceback
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any, TextIO

from py_trees.common import Status

from . import __version__
from .backend import Backend, BackendConfig
from .blackboard import Blackboard
from .build import WiringTree, build_tree
from .builtins import default_registry
from .context import TIME_EPS_S, Clock, RunContext
from .errors import NodeError, UserError
from .faults import FaultPlan, Scope, parse_plan
from .leaf import failure_reason_of
from .record import RunRecord, default_run_dir
from .registry import Registry
from .signals import StopRequest, catch
from .spec import TreeSpec, display_path, load_tree
from .viz import dot_tree, have_graphviz, render_graphviz, text_tree

DEFAULT_BACKEND = "pybullet"
DEFAULT_PERIOD_S = 0.01  # DESIGN §6: 10 ms of robot time, the control period of thesis ch. 4
BRAKE_LIMIT_S = 2.0  # the longest controlled stop waited for before the safe stop

EXIT_SUCCESS, EXIT_FAILURE, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
_EXIT = {
    "SUCCESS": EXIT_SUCCESS,
    "FAILURE": EXIT_FAILURE,
    "ERROR": EXIT_FAILURE,
    "INTERRUPTED": EXIT_INTERRUPTED,
}


@dataclass
class RunOptions:
    """What ``wiring-bt run`` was asked; ``None`` means the tree file's value (or the default)."""

    backend: str | None = None
    scene: str | None = None
    seed: int | None = None
    gui: bool = False
    realtime: bool = False
    inject: Sequence[str] = ()
    max_time_s: float | None = None
    out_dir: Path | None = None
    console: TextIO | None = field(default_factory=lambda: sys.stdout)


@dataclass
class RunResult:
    status: str
    exit_code: int
    run_dir: Path
    summary: dict[str, Any]


@dataclass
class Prepared:
    """Everything checked before anything moves."""

    spec: TreeSpec
    tree: WiringTree
    config: BackendConfig
    plan: FaultPlan
    period_s: float
    registry: Registry


def prepare(tree_path: str | Path, options: RunOptions, registry: Registry | None = None) -> Prepared:
    """Validate the tree, the flags and the fault plan against the chosen backend.

    Raises:
        UserError: anything wrong with the input (TreeError for the tree file).
    """
    registry = registry or default_registry()
    if options.max_time_s is not None and not (math.isfinite(options.max_time_s) and options.max_time_s > 0):
        raise UserError(f"--max-time must be a positive number of seconds, got {options.max_time_s:g}")
    if options.out_dir is not None:
        check_out_dir(options.out_dir)
    spec = load_tree(tree_path, registry, backend_kind=options.backend)
    kind = spec.backend.get("kind", DEFAULT_BACKEND)
    factory = registry.backend(kind)
    plan = parse_plan(options.inject)
    supported = getattr(factory, "supported_faults", frozenset())
    for fault in plan.faults:
        if fault.name not in supported:
            can = ", ".join(sorted(supported)) or "none"
            raise UserError(f"--inject {fault}: backend '{kind}' cannot apply fault '{fault.name}' (it applies: {can})")
    config = BackendConfig(
        kind=kind,
        scene=options.scene if options.scene is not None else spec.backend.get("scene"),
        seed=options.seed if options.seed is not None else spec.backend.get("seed", 0),
        gui=options.gui,
        realtime=options.realtime,
        # randomize: false asks for the nominal cell (the scene file's own key, overridden)
        options={"randomize": spec.backend["randomize"]} if "randomize" in spec.backend else {},
    )
    # A fault this world gives nothing to act on (a wire, terminal or camera it lacks) is
    # refused here, before a run directory exists (DESIGN §8).
    check_faults = getattr(factory, "check_faults", None)
    if check_faults is not None and plan:
        check_faults(plan, config)
    period_s = float(spec.backend.get("period_s", DEFAULT_PERIOD_S))
    return Prepared(spec, build_tree(spec, registry), config, plan, period_s, registry)


def check_out_dir(path: Path) -> None:
    """Refuse, before the run, a ``--out`` that cannot hold a run directory (UserError)."""
    if not str(path).strip():
        raise UserError("--out: an empty path (give a directory, or leave --out out for logs/...)")
    if path.exists() and not path.is_dir():
        raise UserError(f"--out {path}: exists and is not a directory")
    existing = next((p for p in path.absolute().parents if p.exists()), None)
    if existing is not None and not existing.is_dir():
        raise UserError(f"--out {path}: {display_path(existing)} is not a directory")
    # Anything else (/proc, no permission, ...) fails making the directory: a UserError too.


class _Stopped(Exception):
    """A stop signal came before the tree was first ticked."""


# The libraries whose versions decide what a simulated run does (contacts, IK, trajectories,
# the networks): the same tree and seed on another install can take another path.
SIMULATION_LIBRARIES = ("numpy", "pybullet", "pin", "ruckig", "coal", "torch", "py_trees", "opencv-python-headless")


def library_versions() -> dict[str, str | None]:
    """Installed versions of :data:`SIMULATION_LIBRARIES` (None: not installed)."""
    versions: dict[str, str | None] = {}
    for name in SIMULATION_LIBRARIES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


class Runner:
    """Ticks one prepared tree on one backend and records the run."""

    def __init__(self, prepared: Prepared, options: RunOptions):
        self.prepared = prepared
        self.options = options
        self.tree = prepared.tree
        self.clock = Clock(prepared.period_s)
        self._nodes = list(self.tree.nodes())
        self._last: dict[Any, Status] = {}
        self.motion: Any = None
        self._fault_acts: dict[str, int] = {}
        self._tree_ticks = 0  # how often the tree was ticked (braking after a halt is not)
        self._brake_ticks = 0

    def run(self, backend_factory: Any = None) -> RunResult:
        prepared, options = self.prepared, self.options
        factory = backend_factory or prepared.registry.backend(prepared.config.kind)
        backend: Backend = factory(prepared.config)  # may raise UserError (bad scene, ...)
        run_dir = options.out_dir or default_run_dir(prepared.spec.name, prepared.config.seed)
        try:
            record = RunRecord(run_dir, self.clock, options.console)
        except OSError as exc:
            backend.close()
            raise UserError(f"cannot write the run directory {run_dir}: {exc.strerror or exc}") from exc
        self.record = record
        events = record.events
        self._write_pictures()
        context = RunContext(
            clock=self.clock,
            blackboard=Blackboard(prepared.spec.blackboard),
            events=events,
            backend=backend,
            faults=prepared.plan,
            seed=int(prepared.config.seed),
        )
        started_utc = datetime.now(timezone.utc).isoformat(timespec="seconds")
        wall0 = time.perf_counter()
        status, reason, failed_node, error = "ERROR", None, None, None
        events.emit(
            "run.start",
            tree=prepared.spec.name,
            file=display_path(prepared.spec.path),
            backend=prepared.config.kind,
            seed=prepared.config.seed,
            run_dir=str(run_dir),
        )
        stop: StopRequest | None = None
        try:
            with catch() as stop:
                if stop.is_set():  # a signal before anything started: nothing to halt
                    raise _Stopped
                backend.start(prepared.plan)
                for fault in prepared.plan.faults:
                    events.emit("fault.injected", fault=str(fault), **fault.params)
                context.scope.listeners.append(self._scope_listener(backend))
                self._drain(backend)  # scene-time faults act as the world is built
                context.motion = self.motion = make_motion(backend, self.clock.period_s, events.emit)
                self.tree.setup(context)
                status, reason = self._loop(backend, stop, wall0)
        except (KeyboardInterrupt, _Stopped):
            status = "INTERRUPTED"
            reason = stop.reason if stop is not None and stop.is_set() else "interrupted (Ctrl-C, SIGINT)"
        except UserError as exc:  # bad input found only at run time (e.g. by the backend)
            status, reason, error = "ERROR", str(exc), exc
        except Exception as exc:
            status = "ERROR"
            reason = str(exc) if isinstance(exc, NodeError) else f"{type(exc).__name__}: {exc}"
            error = exc
            events.emit("run.error", reason=reason, traceback=traceback.format_exc(), level="error")
        finally:
            self._shut_down(backend, status)
        if status == "FAILURE" and reason is None:
            found = failure_reason_of(self.tree.root)
            if found:
                failed_node, reason = self.tree.path(found[0]), found[1]
            else:
                reason = f"{self.tree.root.name} failed"
        if status == "ERROR" and isinstance(error, NodeError):
            failed_node = error.node_path
        summary = {
            "status": status,
            "reason": reason,
            "failed_node": failed_node,
            "tree": prepared.spec.name,
            "tree_file": display_path(prepared.spec.path),
            "seed": prepared.config.seed,
            "backend": prepared.config.kind,
            "scene": prepared.config.scene,
            "period_s": self.clock.period_s,
            # Robot time of the last tree tick (the first is at 0): (ticks - 1) x period.
            "sim_time_s": round(max(self._tree_ticks - 1, 0) * self.clock.period_s, 6),
            "wall_time_s": round(time.perf_counter() - wall0, 4),
            "ticks": self._tree_ticks,
            "brake_s": round(self._brake_ticks * self.clock.period_s, 6),
            "faults": [{**f.as_dict(), "acted": self._fault_acts.get(str(f), 0)} for f in prepared.plan.faults],
            "failures": events.failures,
            "failures_total": events.failures_total,
            "started_utc": started_utc,
            "wiring_bt_version": __version__,
            "libraries": library_versions(),
        }
        summary.update(events.tables)
        summary.update(events.sections)
        for fault in prepared.plan.faults:
            if not self._fault_acts.get(str(fault)) and status != "ERROR":
                # Accepted, but its wire, terminal or try never came: say so, never pretend.
                events.emit("fault.unused", fault=str(fault), level="warning")
        exit_code = EXIT_USAGE if isinstance(error, UserError) else _EXIT[status]
        events.emit("run.end", status=status, reason=reason, exit_code=exit_code)
        record.write_summary(summary)
        record.close()
        return RunResult(status, exit_code, run_dir, summary)

    def _loop(self, backend: Backend, stop: StopRequest, wall0: float) -> tuple[str, str | None]:
        period, max_time = self.clock.period_s, self.options.max_time_s
        while True:
            root_status = self.tree.tick()
            self._tree_ticks += 1
            self._observe()
            if root_status == Status.SUCCESS:
                return "SUCCESS", None
            if root_status == Status.FAILURE:
                return "FAILURE", None
            if stop.is_set():
                return "INTERRUPTED", stop.reason
            if max_time is not None and self.clock.now_s + TIME_EPS_S >= max_time:
                return "FAILURE", f"--max-time {max_time:g} s of robot time reached"
            # One setpoint per step: the motion layer streams exactly what the backend runs.
            if self.motion is not None:
                self.motion.update(self.clock.now_s)
            backend.step(period)
            self.clock.advance()
            self._drain(backend)
            if self.options.realtime:
                lag = self.clock.now_s - (time.perf_counter() - wall0)
                if lag > 0:
                    time.sleep(lag)

    def _scope_listener(self, backend: Backend) -> Any:
        """Tell the backend, and the log, each time the tree enters another item or try."""
        on_scope = getattr(backend, "on_scope", None)
        events = self.record.events

        def listener(scope: Scope) -> None:
            events.emit("scope", wire=scope.wire, terminal=scope.terminal, attempt=scope.attempt, level="debug")
            if on_scope is not None:
                on_scope(scope)

        return listener

    def _drain(self, backend: Backend) -> None:
        """Log what the world reports of itself (a fault acting, ...), counting each fault's acts."""
        take = getattr(backend, "take_events", None)
        if take is None:
            return
        for name, fields in take():
            if name == "fault.acted":
                key = fields.get("fault", "")
                self._fault_acts[key] = self._fault_acts.get(key, 0) + 1
            self.record.events.emit(name, **fields)

    def _observe(self) -> None:
        """Log each status change and snapshot the tree when anything changed."""
        changed = False
        info, events = self.tree.info, self.record.events
        for node in self._nodes:
            status = node.status
            previous = self._last.get(node.id, Status.INVALID)
            if status is not previous:
                changed = True
                self._last[node.id] = status
                meta = info[node.id]
                events.emit(
                    "node.status",
                    node_path=meta.path,
                    node_type=meta.type,
                    status=status.value,
                    previous=previous.value,
                    level="debug",
                )
        if changed:
            self.record.snapshot(text_tree(self.tree, "unicode", statuses=True))

    def _brake(self, backend: Backend) -> None:
        """Let the arm come to a controlled, jerk-limited stop before the safe stop."""
        motion = self.motion
        if motion is None or not motion.busy:
            return
        motion.stop()
        limit = self.clock.ticks + int(BRAKE_LIMIT_S / self.clock.period_s)
        while motion.busy and self.clock.ticks < limit:
            motion.update(self.clock.now_s)
            backend.step(self.clock.period_s)
            self.clock.advance()
            self._brake_ticks += 1
            self._drain(backend)
        self.record.events.emit("run.braked", stopped=not motion.busy)

    def _shut_down(self, backend: Backend, status: str) -> None:
        """Halt running nodes, brake, stop the robot safely, close the backend; never raises."""
        events = self.record.events
        running = self.tree.root.status == Status.RUNNING
        steps = (
            ("halt", self.tree.halt),
            ("brake", lambda: self._brake(backend)),
            ("safe_stop", backend.safe_stop),
            ("close", backend.close),
        )
        for step, action in steps:
            try:
                if step == "halt":
                    if not running:
                        continue
                    events.emit("run.halt", reason=status.lower())
                action()
                if step == "halt":
                    self._observe()
            except Exception as exc:
                events.emit(f"run.{step}_error", reason=f"{type(exc).__name__}: {exc}", level="error")

    def _write_pictures(self) -> None:
        dot = dot_tree(self.tree)
        self.record.write_text("tree.dot", dot)
        if have_graphviz():
            try:
                render_graphviz(dot, "svg", self.record.run_dir / "tree.svg")
            except UserError as exc:
                self.record.events.emit("record.svg_failed", reason=str(exc), level="warning")


@functools.lru_cache(maxsize=4)
def _kinematics(urdf: str) -> Any:
    from .motion.kinematics import Kinematics

    return Kinematics(Path(urdf))


def make_motion(backend: Backend, period_s: float, on_event: Any = None, guarded: bool = True) -> Any:
    """The motion executor for a backend with an arm (``None`` for one without). Guarded (as
    every run is): planned paths checked against the backend's cell model (``cell_model()``,
    if it has one), every motion watched by the contact monitor."""
    if not getattr(backend, "provides_robot", False) or not hasattr(backend, "robot_urdf"):
        return None
    from .motion.collision import CollisionModel
    from .motion.executor import MotionExecutor
    from .motion.monitor import ContactMonitor

    kinematics = _kinematics(str(backend.robot_urdf))
    if not guarded:
        return MotionExecutor(backend, kinematics, period_s, on_event=on_event)
    cell = backend.cell_model() if hasattr(backend, "cell_model") else []
    collision = CollisionModel(Path(backend.robot_urdf), cell, kinematics.joint_names)
    monitor = ContactMonitor(kinematics.model, period_s)
    return MotionExecutor(backend, kinematics, period_s, collision=collision, monitor=monitor, on_event=on_event)


def run_tree(tree_path: str | Path, options: RunOptions | None = None) -> RunResult:
    """Validate, then run a tree file; see :class:`RunOptions`.

    Raises:
        UserError: invalid input, before anything moved (exit status 2).
    """
    options = options or RunOptions()
    prepared = prepare(tree_path, options)
    return Runner(prepared, options).run()
