"""Campaigns (DESIGN §4, §9): many seeded episodes of one tree on Ray, nothing lost.

Each seed is one episode, run as ``wiring-bt run`` runs it, in a Ray task with a process of
its own (``max_calls=1``: a fresh interpreter and PyBullet client per episode, so nothing
leaks from one seed into the next and the rows do not depend on the worker count). The tree
file, the files it includes and a scene file travel with the task as bytes, and the run
directory comes back the same way, so a worker on another machine needs only the installed
package.

Nothing is lost: each finished episode's record is written to ``DIR/runs/s<seed>/`` and then
one line is appended to ``DIR/episodes.jsonl`` and flushed to disk before the next result is
taken. An episode that raises, crashes its worker (a PyBullet segfault), runs past the
wall-clock limit or loses its node is recorded as ``ERROR`` with the cause. On Ctrl-C the
running episodes are cancelled (each run halts its tree and stops the robot safely), nothing
half-done is recorded, and ``--resume`` runs just the seeds not yet in ``episodes.jsonl``.

Ray is started embedded and bound to a loopback address (127.0.0.2: Ray rewrites
``127.0.0.1`` to the machine's interface address), or joined by ``--address`` with token
authentication (Ray 2.60). See ``../shared/notes/ray-measurements.md``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, TextIO

from .campaign_figures import EPISODES_FILE, read_episodes, read_settings, write_figures
from .errors import UserError
from .record import safe_name
from .runner import EXIT_FAILURE, EXIT_INTERRUPTED, RunOptions, check_out_dir, prepare
from .signals import catch
from .spec import display_path

LOOPBACK_NODE_IP = "127.0.0.2"  # Ray leaves this one alone (it rewrites 127.0.0.1)
MAX_SEEDS = 100_000
CANCEL_GRACE_S = 20.0  # how long cancelled episodes get to halt, brake and stop safely
LOST_GRACE_S = 5.0  # how long episodes still running on a cluster that died get to report
POLL_S = 0.5  # how often the driver looks at stop requests and wall-clock limits


# ---------------------------------------------------------------------------------------
# What travels to a worker


@dataclass(frozen=True)
class Bundle:
    """A tree file, the files it includes and a scene file, as bytes under relative paths."""

    main: str
    files: dict[str, bytes]
    scene: str | None  # a preset's name, or the relative path of a bundled scene file

    @property
    def digest(self) -> str:
        """sha256 over every file (path and bytes) and the scene: the campaign's identity."""
        h = hashlib.sha256()
        for name in sorted(self.files):
            h.update(name.encode() + b"\0" + self.files[name] + b"\0")
        h.update(f"main={self.main};scene={self.scene}".encode())
        return h.hexdigest()[:16]

    def unpack(self, root: Path) -> Path:
        """Write the files under ``root``; the tree file's path there."""
        for name, data in self.files.items():
            target = root / name
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
        return root / self.main


def bundle_tree(files: Sequence[Path], scene: str | None) -> Bundle:
    """Pack ``files`` (the tree file first, then its includes) and, if ``scene`` names a
    scene *file*, that file too, under paths relative to their common folder."""
    paths = [Path(p).resolve() for p in files]
    scene_path = None
    if scene is not None and Path(scene).suffix.lower() in (".yaml", ".yml") and Path(scene).is_file():
        scene_path = Path(scene).resolve()
        paths.append(scene_path)
    root = Path(os.path.commonpath([p.parent for p in paths]))
    packed = {p.relative_to(root).as_posix(): p.read_bytes() for p in paths}
    main = paths[0].relative_to(root).as_posix()
    return Bundle(main, packed, scene_path.relative_to(root).as_posix() if scene_path else scene)


@dataclass(frozen=True)
class EpisodeJob:
    """One seed of a campaign, as the worker runs it."""

    bundle: Bundle
    seed: int
    inject: tuple[str, ...] = ()
    backend: str | None = None


@dataclass
class EpisodeResult:
    """What an episode sends back: its row for ``episodes.jsonl`` and its run directory."""

    row: dict[str, Any]
    files: dict[str, bytes] = field(default_factory=dict)


def run_episode(job: EpisodeJob, backend_factory: Any = None) -> EpisodeResult:
    """Run one seed as ``wiring-bt run`` would, in a scratch folder of this process, and
    return its row and its run directory's files.

    ``backend_factory`` replaces the backend class (a benchmark's inspecting subclass, say);
    an episode function of your own can call this and add fields to the row.
    """
    from .runner import Runner

    with tempfile.TemporaryDirectory(prefix="wiring-bt-episode-") as tmp, _chdir(tmp):
        tree = job.bundle.unpack(Path("tree"))
        scene = f"tree/{job.bundle.scene}" if job.bundle.scene in job.bundle.files else job.bundle.scene
        run_dir = Path("runs") / f"s{job.seed}"
        options = RunOptions(
            backend=job.backend, scene=scene, seed=job.seed, inject=job.inject, out_dir=run_dir, console=None
        )
        try:
            result = Runner(prepare(tree, options), options).run(backend_factory=backend_factory)
        except UserError as exc:  # refused by the worker although the driver accepted it
            return EpisodeResult(error_row(job.seed, f"refused on the worker: {exc}", 0.0))
        summary = result.summary
        files = {p.relative_to(run_dir).as_posix(): p.read_bytes() for p in sorted(run_dir.rglob("*")) if p.is_file()}
    row = {
        "seed": job.seed,
        "status": summary["status"],
        "reason": summary.get("reason"),
        "failed_node": summary.get("failed_node"),
        "tree": summary["tree"],
        "backend": summary["backend"],
        "scene": summary.get("scene"),
        "faults": summary.get("faults", []),
        "robot_s": summary["sim_time_s"],
        "wall_s": summary["wall_time_s"],
        "ticks": summary["ticks"],
        "connections": summary.get("connections", []),
        "reshape": summary.get("reshape"),
        "run": f"runs/s{job.seed}",
    }
    return EpisodeResult(row, files)


def error_row(seed: int, reason: str, wall_s: float) -> dict[str, Any]:
    """The row of an episode that did not end by itself (crash, limit, lost worker)."""
    return {
        "seed": seed,
        "status": "ERROR",
        "reason": reason,
        "failed_node": None,
        "robot_s": None,
        "wall_s": round(wall_s, 4),
        "connections": [],
        "reshape": None,
        "run": None,
    }


@contextlib.contextmanager
def _chdir(path: str | Path) -> Iterator[None]:
    previous = os.getcwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(previous)


def _episode_task(episode: Callable[[EpisodeJob], EpisodeResult], job: EpisodeJob) -> EpisodeResult:
    return episode(job)


# ---------------------------------------------------------------------------------------
# The driver


def parse_seeds(text: str) -> list[int]:
    """``A-B`` (inclusive), ``N``, or a comma list of those: the seeds in order, each once.

    Raises:
        UserError: anything else, a range backwards, or more than MAX_SEEDS seeds.
    """
    seeds: list[int] = []
    for part in text.split(","):
        first, dash, last = part.strip().partition("-")
        try:
            a = int(first)
            b = int(last) if dash else a
        except ValueError:
            raise UserError(f"--seeds {text}: give A-B (e.g. 0-19), N, or a comma list of those") from None
        if a < 0 or b < a:
            raise UserError(f"--seeds {text}: '{part.strip()}' is not a range of seeds >= 0 (A <= B)")
        if len(seeds) + b - a + 1 > MAX_SEEDS:
            raise UserError(f"--seeds {text}: more than {MAX_SEEDS} seeds")
        seeds.extend(range(a, b + 1))
    return list(dict.fromkeys(seeds))


@dataclass
class CampaignOptions:
    """What ``wiring-bt campaign`` was asked."""

    tree: Path
    seeds: list[int]
    inject: Sequence[str] = ()
    scene: str | None = None
    backend: str | None = None
    workers: int | None = None  # default: the embedded cluster's cores, or the cluster's CPUs
    address: str | None = None
    out_dir: Path | None = None
    resume: bool = False
    max_time_s: float | None = None  # wall clock per episode
    console: TextIO | None = field(default_factory=lambda: sys.stderr)  # progress and one line per episode


@dataclass
class CampaignResult:
    exit_code: int
    out_dir: Path
    figures: dict[str, Any]
    interrupted: bool = False


class Campaign:
    """Runs the seeds of :class:`CampaignOptions` on Ray and records every episode."""

    def __init__(self, options: CampaignOptions, episode: Callable[[EpisodeJob], EpisodeResult] = run_episode):
        self.options = options
        self.episode = episode
        if options.max_time_s is not None and not options.max_time_s > 0:
            raise UserError(f"--max-time must be a positive number of seconds, got {options.max_time_s:g}")
        if options.workers is not None and options.workers < 1:
            raise UserError(f"--workers must be at least 1, got {options.workers}")
        if not options.seeds:
            raise UserError("--seeds: no seeds given")
        # Everything the run would refuse is refused here, before Ray starts (exit 2).
        run_options = RunOptions(backend=options.backend, scene=options.scene, inject=options.inject, console=None)
        self.prepared = prepared = prepare(options.tree, run_options)
        scene = options.scene if options.scene is not None else prepared.spec.backend.get("scene")
        self.bundle = bundle_tree(prepared.spec.files or (prepared.spec.path,), scene)
        self.settings = {
            "tree": prepared.spec.name,
            "tree_file": display_path(prepared.spec.path),
            "tree_digest": self.bundle.digest,
            "backend": prepared.config.kind,
            "scene": scene,
            "faults": list(options.inject),
        }
        self.out_dir = options.out_dir or _default_out_dir(prepared.spec.name)
        self.recorded = self._check_out_dir()
        self.todo = [s for s in options.seeds if s not in self.recorded]
        self.lost: str | None = None  # why the cluster went away under the campaign, if it did

    def _check_out_dir(self) -> set[int]:
        out, options = self.out_dir, self.options
        check_out_dir(out)
        rows = read_episodes(out, repair=options.resume) if out.is_dir() else []
        if rows and not options.resume:
            raise UserError(
                f"{display_path(out)} already holds a campaign ({len(rows)} episodes): "
                "--resume to run the seeds it lacks, or give another --out"
            )
        if options.resume:
            before = read_settings(out) or {}
            for key in ("tree_digest", "backend", "scene", "faults"):
                if key in before and before[key] != self.settings[key]:
                    what = "the tree or a file it includes changed" if key == "tree_digest" else f"{key} differs"
                    raise UserError(
                        f"--resume {display_path(out)}: {what} (was {before[key]!r}, now "
                        f"{self.settings[key]!r}); resume with the same tree and flags, or give another --out"
                    )
        return {int(row["seed"]) for row in rows}

    # -- running ---------------------------------------------------------------------------

    def run(self) -> CampaignResult:
        out = self.out_dir
        try:
            (out / "runs").mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"cannot write the campaign directory {out}: {exc.strerror or exc}") from exc
        (out / EPISODES_FILE).touch()
        write_figures(out, self.settings, with_report=False)
        interrupted = False
        if self.todo:
            with self._ray() as workers:
                interrupted = self._loop(workers)
        figures = write_figures(out, self.settings, with_report=True)
        figures["interrupted"] = interrupted
        if interrupted:
            code = EXIT_INTERRUPTED
        elif figures["status_counts"].get("ERROR"):
            code = EXIT_FAILURE
        else:
            code = 0
        return CampaignResult(code, out, figures, interrupted)

    @contextlib.contextmanager
    def _ray(self) -> Iterator[int]:
        """Start (or join) Ray for the campaign; yield how many episodes may run at once."""
        options = self.options
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        if options.address:
            os.environ.setdefault("RAY_AUTH_MODE", "token")  # Ray 2.60 heads ask for the token
        import ray

        if ray.is_initialized():
            raise UserError("Ray is already initialised in this process: run the campaign from its own process")
        try:
            if options.address:
                host = options.address.rsplit(":", 1)[0]
                node_ip = host if host.startswith("127.") else None
                ray.init(
                    address=options.address,
                    _node_ip_address=node_ip,
                    log_to_driver=False,
                    logging_level="ERROR",
                    configure_logging=True,
                )
                workers = options.workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
            else:
                workers = options.workers or os.cpu_count() or 1
                ray.init(
                    # "local": always a new cluster of our own, never one that ray_current_cluster
                    # or RAY_ADDRESS points at (a user's standing head, or a stale file of one)
                    address="local",
                    num_cpus=workers,
                    include_dashboard=False,
                    log_to_driver=False,
                    logging_level="ERROR",
                    configure_logging=True,
                    _node_ip_address=LOOPBACK_NODE_IP,
                )
        except Exception as exc:  # ConnectionError, auth, a port in use, ...
            where = f"join the Ray cluster at {options.address}" if options.address else "start an embedded Ray"
            raise UserError(f"cannot {where}: {type(exc).__name__}: {exc}") from exc
        try:
            yield workers
        finally:
            ray.shutdown()

    def _loop(self, workers: int) -> bool:
        """Keep ``workers`` episodes running until every seed is recorded or a stop comes;
        True if stopped."""
        import ray
        from ray.exceptions import GetTimeoutError, RayError, TaskCancelledError, WorkerCrashedError
        from tqdm import tqdm

        options = self.options
        task = ray.remote(num_cpus=1, max_calls=1, max_retries=0)(_episode_task)
        episode_ref = ray.put(self.episode)
        pending = list(self.todo)
        running: dict[Any, tuple[int, float]] = {}
        timed_out: set[int] = set()
        lost_at = 0.0
        rows = read_episodes(self.out_dir)
        ok = sum(r["status"] == "SUCCESS" for r in rows)
        bar = tqdm(
            total=len(self.todo),
            desc="episodes",
            unit="ep",
            file=options.console or sys.stderr,
            dynamic_ncols=True,
            disable=options.console is None,
        )

        def say(message: str) -> None:
            if options.console is not None:
                bar.write(message, file=options.console)

        def postfix() -> None:
            done = len(rows)
            bar.set_postfix_str(f"ok {ok}/{done}" + (f" ({100 * ok / done:.0f} %)" if done else ""))

        def record(seed: int, result: EpisodeResult) -> None:
            nonlocal ok
            row = result.row
            if result.files:
                self._write_run(seed, result.files)
            with (self.out_dir / EPISODES_FILE).open("a", encoding="utf-8") as f:
                f.write(json.dumps(row, sort_keys=True) + "\n")
                f.flush()
                os.fsync(f.fileno())
            rows.append(row)
            ok += row["status"] == "SUCCESS"
            bar.update(1)
            postfix()
            if row["status"] != "SUCCESS":
                say(f"s{seed}: {row['status']}  {row.get('reason') or ''}".rstrip())

        postfix()
        interrupted = False
        with catch() as stop:
            while pending or running:
                while pending and len(running) < workers and not stop.is_set() and self.lost is None:
                    seed = pending.pop(0)
                    job = EpisodeJob(self.bundle, seed, tuple(options.inject), options.backend)
                    running[task.remote(episode_ref, job)] = (seed, time.monotonic())
                if stop.is_set():
                    interrupted = True
                    break
                if self.lost is not None and (not running or time.monotonic() - lost_at > LOST_GRACE_S):
                    break  # the rest of the running ones are not recorded: --resume runs them
                ready, _ = ray.wait(list(running), num_returns=1, timeout=POLL_S)
                for ref in ready:
                    seed, started = running.pop(ref)
                    wall = time.monotonic() - started
                    if self.lost is None and not options.address:
                        # Ray quick-exits a driver that reads a result from a dead node's object
                        # store (ray-project/ray#53679): the embedded node is checked first.
                        gone = self._embedded_dead()
                        if gone is not None:
                            self.lost, lost_at = gone, time.monotonic()
                    if self.lost is not None and not options.address:
                        record(seed, EpisodeResult(error_row(seed, f"lost its worker: {self.lost}", wall)))
                        continue
                    try:
                        result = ray.get(ref)
                    except RayError as exc:
                        if stop.is_set():
                            continue  # interrupted with the campaign: not recorded, rerun on --resume
                        gone = self._cluster_gone(exc)
                        if gone is not None:
                            if self.lost is None:
                                self.lost, lost_at = gone, time.monotonic()
                            why = f"lost its worker: {gone}"
                        elif seed in timed_out:
                            why = f"ran past --max-time {options.max_time_s:g} s (wall clock); its worker was stopped"
                        elif isinstance(exc, (TaskCancelledError, WorkerCrashedError)):
                            why = "its worker process died while running it (a segfault, out of memory, or killed)"
                        else:
                            why = _task_error(exc)
                        result = EpisodeResult(error_row(seed, why, wall))
                    if result.row["status"] == "INTERRUPTED" and not stop.is_set():
                        # Stopped from outside (a signal to the worker): an error of the campaign.
                        result.row["status"] = "ERROR"
                    if result.row["status"] == "INTERRUPTED":
                        self._write_run(seed, result.files)
                        continue
                    record(seed, result)
                if options.max_time_s is not None:
                    now = time.monotonic()
                    for ref, (seed, started) in running.items():
                        if seed not in timed_out and now - started > options.max_time_s:
                            timed_out.add(seed)
                            ray.cancel(ref, force=True)
            if interrupted and running:
                say(f"stopping {len(running)} running episode(s) safely; --resume runs the rest")
                for ref in running:
                    ray.cancel(ref)  # KeyboardInterrupt in the episode: halt, brake, safe stop
                for ref, (seed, _) in running.items():
                    try:
                        result = ray.get(ref, timeout=CANCEL_GRACE_S)
                    except (RayError, GetTimeoutError):
                        continue
                    if result.row["status"] == "INTERRUPTED":
                        self._write_run(seed, result.files)
                    else:
                        record(seed, result)  # it finished before the cancel reached it
        bar.close()
        if self.lost is not None and pending:
            say(f"the Ray cluster is gone ({self.lost}); {len(pending)} seed(s) not run: --resume runs them")
        return interrupted

    def _cluster_gone(self, exc: BaseException) -> str | None:
        """Why nothing more can run, if so: our own raylet died, or (embedded) a process of
        the one-node cluster did. A standing cluster may lose a node and go on."""
        from ray.exceptions import LocalRayletDiedError, NodeDiedError

        if isinstance(exc, LocalRayletDiedError):
            return "this machine's raylet died" if self.options.address else "the embedded Ray's raylet died"
        if self.options.address:
            return None
        if isinstance(exc, NodeDiedError):
            return "the embedded Ray's node died"
        return self._embedded_dead()

    @staticmethod
    def _embedded_dead() -> str | None:
        """Which of the embedded cluster's processes exited, if any."""
        try:  # Ray has no public call for its own processes; the driver's Node knows them
            import ray

            node = ray._private.worker._global_node
            dead = node.dead_processes() if node is not None else []
        except Exception:
            return None
        if not dead:
            return None
        return "the embedded Ray's " + ", ".join(f"{name} exited ({proc.returncode})" for name, proc in dead)

    def _write_run(self, seed: int, files: dict[str, bytes]) -> None:
        """The episode's run directory, replaced whole (a rerun after --resume overwrites)."""
        target = self.out_dir / "runs" / f"s{seed}"
        partial = target.with_name(target.name + ".partial")
        shutil.rmtree(partial, ignore_errors=True)
        for name, data in files.items():
            path = partial / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        shutil.rmtree(target, ignore_errors=True)
        partial.rename(target)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def _task_error(exc: BaseException) -> str:
    """A task's exception as one line: the episode's own exception where Ray wraps one."""
    cause = getattr(exc, "cause", None)
    if cause is not None and not isinstance(cause, type(exc)):
        return f"the episode raised {type(cause).__name__}: {_first_line(cause)}"
    return f"{type(exc).__name__}: {_first_line(exc)}"


def _default_out_dir(tree_name: str, base: Path = Path("logs")) -> Path:
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    return base / f"{stamp}-{safe_name(tree_name)}-campaign"
