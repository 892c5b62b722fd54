"""Campaigns on Ray (DESIGN §4, §9): every seed recorded once, nothing lost on a crash, a
limit or Ctrl-C, the same rows whatever the worker count, an embedded or a standing cluster,
the figures, and the report as a real browser shows it."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from wiring_bt.campaign import Bundle, EpisodeJob, bundle_tree, parse_seeds, read_episodes, run_episode
from wiring_bt.campaign_figures import campaign_figures, normalise_reason, quantile, wilson
from wiring_bt.errors import UserError
from wiring_bt.spec import load_tree

pytest.importorskip("ray")

# Two coins per episode (one per connection, each retried once): seeds differ in outcome and
# in how many tries they took; the waits make each episode take a moment of robot time.
COIN_TREE = """\
version: 1
name: coin
backend: {kind: none}
blackboard:
  netlist:
    - {wire: W1, terminal: X1.1}
    - {wire: W2, terminal: X1.2}
root:
  for_each:
    items: "{netlist}"
    as: connection
    report: connections
    child:
      retry:
        name: coin until heads
        attempts: 2
        child:
          sequence:
            children:
              - wait: {seconds: WAIT}
              - chance: {p: 0.6, reason: "P(good) below threshold"}
"""


def write_tree(folder: Path, wait_s: float = 0.5, name: str = "coin.yaml") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(COIN_TREE.replace("WAIT", str(wait_s)))
    return path


def campaign(*args: str, cwd: Path, timeout: float = 240, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "wiring_bt", "campaign", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, **(env or {})},
    )


def campaign_under_way(folder: Path, rows: int) -> subprocess.Popen:
    """``wiring-bt campaign coin.yaml --seeds 0-7 --workers 2 --out camp`` started in
    ``folder``, returned once ``rows`` episodes are recorded."""
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "wiring_bt",
            "campaign",
            "coin.yaml",
            *("--seeds", "0-7", "--workers", "2"),
            "--out",
            "camp",
        ],
        cwd=folder,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(read_episodes(folder / "camp")) < rows:
        time.sleep(0.2)
    return proc


def without_wall(rows: list[dict]) -> dict[int, dict]:
    return {row["seed"]: {k: v for k, v in row.items() if k != "wall_s"} for row in rows}


# The tests that read ``twenty`` run on one xdist worker (``--dist loadgroup``): a module
# fixture is made once per worker that needs it, and it is two campaigns (90 s on a loaded
# machine of two cores) — made on both workers it cost the suite that much a second time.
TWENTY = pytest.mark.xdist_group("campaign-twenty")


@pytest.fixture(scope="module")
def twenty(tmp_path_factory) -> dict:
    """One campaign of 20 seeds on 2 workers and the first 8 of them on 1 worker (shared)."""
    root = tmp_path_factory.mktemp("campaign")
    write_tree(root)
    two = campaign("coin.yaml", "--seeds", "0-19", "--workers", "2", "--out", "two", cwd=root)
    one = campaign("coin.yaml", "--seeds", "0-7", "--workers", "1", "--out", "one", cwd=root)
    return {"root": root, "two": two, "one": one}


# -- the embedded cluster --------------------------------------------------------------------


@TWENTY
def test_a_campaign_of_twenty_seeds_on_two_workers_records_each_once(twenty):
    done, root = twenty["two"], twenty["root"]
    assert done.returncode == 0, done.stderr
    rows = read_episodes(root / "two")
    assert sorted(r["seed"] for r in rows) == list(range(20))
    figures = json.loads((root / "two" / "campaign.json").read_text())
    # The last line printed is campaign.json on one line.
    printed = json.loads(done.stdout.strip().splitlines()[-1])
    assert printed.pop("interrupted") is False
    assert printed == figures
    statuses = {r["status"] for r in rows}
    assert statuses == {"SUCCESS", "FAILURE"}, "the coin must land both ways over 20 seeds"
    assert figures["episodes"] == 20
    assert figures["success"]["ok"] == sum(r["status"] == "SUCCESS" for r in rows)
    assert figures["connections"]["total"] == sum(len(r["connections"]) for r in rows)
    low, high = figures["success"]["wilson95"]
    assert low < figures["success"]["rate"] < high
    # Every row's record is there, complete, and says what the row says.
    for row in rows:
        summary = json.loads((root / "two" / row["run"] / "summary.json").read_text())
        assert (summary["seed"], summary["status"], summary["reason"]) == (row["seed"], row["status"], row["reason"])
        assert (root / "two" / row["run"] / "events.jsonl").stat().st_size > 0
    # The failures are one reason however the draws went.
    reasons = figures["failure_reasons"]
    assert [r["reason"] for r in reasons] == ["P(good) below threshold (drew #, p = #)"]
    assert reasons[0]["count"] == 20 - figures["success"]["ok"]
    assert "episodes" in done.stderr  # the progress bar
    assert (root / "two" / "report.html").stat().st_size > 10_000


@TWENTY
def test_the_rows_are_the_same_with_one_worker_and_with_two(twenty):
    assert twenty["one"].returncode == 0, twenty["one"].stderr
    one = without_wall(read_episodes(twenty["root"] / "one"))
    two = without_wall(read_episodes(twenty["root"] / "two"))
    assert one == {seed: two[seed] for seed in range(8)}
    assert len({json.dumps(r["connections"]) for r in two.values()}) > 2, "the seeds must draw different coins"


def test_a_campaign_stopped_by_ctrl_c_resumes_with_no_seed_missing_and_none_twice(tmp_path):
    write_tree(tmp_path, wait_s=100.0)  # a second or so of wall time per episode
    proc = campaign_under_way(tmp_path, rows=2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    first = read_episodes(tmp_path / "camp")
    assert 2 <= len(first) < 8, "stopped part-way"
    assert "--resume" in err
    # The episodes that were running were stopped safely: their records say so, no row does.
    interrupted = [
        d.name
        for d in (tmp_path / "camp" / "runs").iterdir()
        if json.loads((d / "summary.json").read_text())["status"] == "INTERRUPTED"
    ]
    assert all(int(name[1:]) not in {r["seed"] for r in first} for name in interrupted)
    assert all(r["status"] in ("SUCCESS", "FAILURE") for r in first)

    again = campaign("coin.yaml", "--seeds", "0-7", "--workers", "2", "--out", "camp", "--resume", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert f"{len(first)} seed(s) already recorded" in again.stdout
    seeds = [r["seed"] for r in read_episodes(tmp_path / "camp")]
    assert sorted(seeds) == list(range(8))
    for name in interrupted:  # rerun: the record is the finished one now
        assert json.loads((tmp_path / "camp" / "runs" / name / "summary.json").read_text())["status"] != "INTERRUPTED"


def test_an_episode_that_crashes_its_worker_is_an_error_and_the_others_finish(tmp_path):
    write_tree(tmp_path)
    script = tmp_path / "crash.py"
    script.write_text(
        textwrap.dedent(
            """\
            import os, signal, sys
            from pathlib import Path
            from wiring_bt.campaign import Campaign, CampaignOptions, run_episode

            def episode(job):
                if job.seed == 3:
                    os.kill(os.getpid(), signal.SIGSEGV)  # as a PyBullet segfault would
                if job.seed == 5:
                    raise RuntimeError("the episode itself broke")
                return run_episode(job)

            options = CampaignOptions(tree=Path("coin.yaml"), seeds=list(range(6)), workers=2, out_dir=Path("camp"))
            sys.exit(Campaign(options, episode).run().exit_code)
            """
        )
    )
    done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=240)
    assert done.returncode == 1, done.stderr  # an ERROR episode: exit 1, after every seed ran
    rows = {r["seed"]: r for r in read_episodes(tmp_path / "camp")}
    assert sorted(rows) == list(range(6))
    assert rows[3]["status"] == "ERROR" and "worker process died" in rows[3]["reason"]
    assert (
        rows[5]["status"] == "ERROR"
        and rows[5]["reason"] == "the episode raised RuntimeError: the episode itself broke"
    )
    assert all(rows[s]["status"] in ("SUCCESS", "FAILURE") for s in rows if s not in (3, 5))
    figures = json.loads((tmp_path / "camp" / "campaign.json").read_text())
    assert figures["status_counts"]["ERROR"] == 2


def test_a_cluster_that_dies_under_the_campaign_ends_it_with_the_cause(tmp_path):
    write_tree(tmp_path, wait_s=400.0)  # a few seconds of wall time per episode
    proc = campaign_under_way(tmp_path, rows=1)
    table = subprocess.run(["ps", "-eo", "pid,ppid,comm"], capture_output=True, text=True).stdout.splitlines()[1:]
    raylets = [
        int(p)
        for p, ppid, *args in (line.split(None, 2) for line in table)
        if int(ppid) == proc.pid and "raylet" in args[0]
    ]
    assert raylets, "the embedded raylet is a child of the campaign"
    for pid in raylets:
        os.kill(pid, signal.SIGKILL)  # as a node lost to the OOM killer would be
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    assert "the Ray cluster is gone" in err and "--resume runs them" in err
    rows = read_episodes(tmp_path / "camp")
    seeds = [r["seed"] for r in rows]
    assert len(seeds) == len(set(seeds)) < 8
    lost = [r for r in rows if r["status"] == "ERROR"]
    assert lost and all(r["reason"].startswith("lost its worker: the embedded Ray's") for r in lost)
    # The seeds not run are not recorded: --resume (tested above) runs them.


def test_an_episode_past_the_wall_clock_limit_is_stopped_and_recorded_as_error(tmp_path):
    write_tree(tmp_path, wait_s=20000.0)  # tens of seconds of wall time
    # RAY_ADDRESS (or a stale ray_current_cluster file) pointing at no cluster: an embedded
    # campaign starts its own all the same.
    done = campaign(
        *("coin.yaml", "--seeds", "0-1", "--workers", "2", "--out", "camp", "--max-time", "3"),
        cwd=tmp_path,
        env={"RAY_ADDRESS": "127.0.0.2:1"},
    )
    assert done.returncode == 1, done.stderr
    rows = read_episodes(tmp_path / "camp")
    assert [r["status"] for r in rows] == ["ERROR", "ERROR"]
    assert all(r["reason"] == "ran past --max-time 3 s (wall clock); its worker was stopped" for r in rows)


@TWENTY
def test_a_standing_head_given_by_address_runs_the_campaign(tmp_path, twenty):
    if shutil.which("ray") is None:
        pytest.skip("the ray command is not installed")
    port = free_port()
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    # --block in a session of its own: the head and its workers end with that session, and no
    # `ray stop` (which stops every Ray on the machine, a user's campaign included) is needed.
    start = ["ray", "start", "--head", "--block", f"--port={port}", "--node-ip-address=127.0.0.2", "--num-cpus=2"]
    head = subprocess.Popen(
        [*start, "--include-dashboard=false", "--disable-usage-stats"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
        start_new_session=True,
    )
    try:
        said = []
        for line in head.stdout:  # the head is up when it says so
            said.append(line)
            if "Ray runtime started" in line:
                break
        else:
            pytest.fail("the head did not start:\n" + "".join(said))
        # The tree lives in a folder the workers are never told about: it travels with the tasks.
        write_tree(tmp_path / "elsewhere")
        done = campaign(
            "elsewhere/coin.yaml", "--seeds", "0-5", "--address", f"127.0.0.2:{port}", "--out", "camp", cwd=tmp_path
        )
    finally:
        os.killpg(head.pid, signal.SIGTERM)
        try:
            head.wait(timeout=5)
        except subprocess.TimeoutExpired:
            os.killpg(head.pid, signal.SIGKILL)  # the whole session: head, raylet and workers
            head.wait(timeout=30)
    assert done.returncode == 0, done.stderr
    rows = without_wall(read_episodes(tmp_path / "camp"))
    embedded = without_wall(read_episodes(twenty["root"] / "two"))
    assert rows == {seed: embedded[seed] for seed in range(6)}


def free_port() -> int:
    """A free port below Ray's worker range (10002-19999)."""
    for port in range(6390, 6500):
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.2", port))
            except OSError:
                continue
            return port
    raise RuntimeError("no free port in 6390-6499")


# -- input ------------------------------------------------------------------------------------


def test_bad_campaign_input_is_refused_before_ray_starts(tmp_path):
    write_tree(tmp_path)
    (tmp_path / "bad.yaml").write_text("version: 1\nroot:\n  chance: {p: 2}\n")
    cases = {
        ("bad.yaml", "--seeds", "0-3"): r"bad\.yaml:3:\d+: .*p",
        ("coin.yaml", "--seeds", "5-2"): r"--seeds 5-2: '5-2' is not a range",
        ("coin.yaml", "--seeds", "a-b"): r"--seeds a-b: give A-B",
        ("coin.yaml", "--seeds", "0-3", "--workers", "0"): r"--workers must be at least 1",
        ("coin.yaml", "--seeds", "0-3", "--inject", "bad_grasp"): r"backend 'none' cannot apply fault 'bad_grasp'",
        ("coin.yaml", "--seeds", "0-3", "--max-time", "-1"): r"--max-time must be a positive",
    }
    for args, pattern in cases.items():
        done = campaign(*args, "--out", "camp", cwd=tmp_path, timeout=60)
        assert done.returncode == 2, (args, done.stdout, done.stderr)
        assert re.search(pattern, done.stderr), (args, done.stderr)
        assert "Traceback" not in done.stderr
        assert not (tmp_path / "camp").exists()


@TWENTY
def test_a_recorded_campaign_is_not_overwritten_and_a_changed_tree_is_not_resumed(tmp_path, twenty):
    shutil.copytree(twenty["root"] / "two", tmp_path / "camp")
    write_tree(tmp_path)
    done = campaign("coin.yaml", "--seeds", "0-3", "--out", "camp", cwd=tmp_path, timeout=60)
    assert done.returncode == 2
    assert "already holds a campaign (20 episodes): --resume" in done.stderr
    write_tree(tmp_path, wait_s=0.7)
    done = campaign("coin.yaml", "--seeds", "0-3", "--out", "camp", "--resume", cwd=tmp_path, timeout=60)
    assert done.returncode == 2
    assert "the tree or a file it includes changed" in done.stderr
    assert len(read_episodes(tmp_path / "camp")) == 20


# -- pieces -----------------------------------------------------------------------------------


def test_a_bundle_carries_the_tree_its_includes_and_a_scene_file(tmp_path):
    lib = tmp_path / "lib"
    lib.mkdir()
    (lib / "steps.yaml").write_text("version: 1\nsubtrees:\n  flip:\n    chance: {p: 0.5}\n")
    trees = tmp_path / "trees"
    trees.mkdir()
    (trees / "main.yaml").write_text(
        "version: 1\nname: main\nbackend: {kind: none}\ninclude: ../lib/steps.yaml\nroot: {subtree: flip}\n"
    )
    spec = load_tree(trees / "main.yaml")
    bundle = bundle_tree(spec.files, None)
    assert bundle.main == "trees/main.yaml" and set(bundle.files) == {"trees/main.yaml", "lib/steps.yaml"}
    shutil.rmtree(trees)
    shutil.rmtree(lib)  # the worker has only the bundle
    result = run_episode(EpisodeJob(bundle, seed=4))
    assert result.row["seed"] == 4 and result.row["status"] in ("SUCCESS", "FAILURE")
    assert {"summary.json", "events.jsonl", "tree.dot"} <= set(result.files)
    assert json.loads(result.files["summary.json"])["tree_file"] == "tree/trees/main.yaml"
    scene = tmp_path / "cell.yaml"
    scene.write_text("name: cell\n")
    spec_file = tmp_path / "t.yaml"
    spec_file.write_text("version: 1\nroot: {succeed: {}}\n")
    with_scene = bundle_tree([spec_file], str(scene))
    assert with_scene.scene == "cell.yaml" and "cell.yaml" in with_scene.files
    assert bundle_tree([spec_file], "switchgear").scene == "switchgear"  # a preset stays a name
    assert Bundle("a", {"a": b"x"}, None).digest != Bundle("a", {"a": b"y"}, None).digest


def test_seed_ranges():
    assert parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert parse_seeds("7") == [7]
    assert parse_seeds("0-2,10-11,2") == [0, 1, 2, 10, 11]
    for bad in ("", "-3", "4-1", "x", "1-2-3", "0-200000"):
        with pytest.raises(UserError):
            parse_seeds(bad)


def test_wilson_interval_against_known_values():
    # Wilson (1927) / Newcombe (1998) Table I: 81/263 -> 0.2553-0.3662; 15/148 -> 0.0624-0.1605.
    low, high = wilson(81, 263)
    assert (round(low, 4), round(high, 4)) == (0.2553, 0.3662)
    low, high = wilson(15, 148)
    assert (round(low, 4), round(high, 4)) == (0.0624, 0.1605)
    assert wilson(0, 10)[0] == 0.0 and wilson(10, 10)[1] == pytest.approx(1.0)
    assert wilson(0, 0) is None


def test_reasons_are_one_reason_whatever_their_numbers():
    assert normalise_reason("P(good) = 0.31 below 0.0724") == normalise_reason("P(good) = 0.27 below 0.0724")
    assert normalise_reason("W1 into X1.2: jammed at 4.5 mm, 3 tries") == "W1 into X1.2: jammed at # mm, # tries"
    assert normalise_reason("collision: 14.2 N at the wrist after 0.03 s") == "collision: # N at the wrist after # s"
    assert normalise_reason(None) == "(no reason given)"


def test_quantiles_and_figures_of_hand_made_rows():
    assert quantile([1, 2, 3, 4], 0.5) == 2.5
    assert quantile([5], 0.9) == 5
    assert quantile([], 0.5) is None
    rows = [
        {
            "seed": 2,
            "status": "FAILURE",
            "reason": "P(good) = 0.2",
            "robot_s": 30.0,
            "wall_s": 40.0,
            "faults": [{"name": "bad_grasp", "wire": "W1", "acted": 1}],
            "connections": [
                {
                    "wire": "W1",
                    "terminal": "X1.1",
                    "status": "FAILURE",
                    "failure_reason": "P(good) = 0.2",
                    "attempts_by_stage": {"grasp": 3},
                    "robot_s": 30.0,
                }
            ],
        },
        {
            "seed": 1,
            "status": "SUCCESS",
            "reason": None,
            "robot_s": 20.0,
            "wall_s": 30.0,
            "faults": [{"name": "bad_grasp", "wire": "W1", "acted": 0}],
            "connections": [
                {
                    "wire": "W1",
                    "terminal": "X1.1",
                    "status": "SUCCESS",
                    "attempts_by_stage": {"grasp": 1},
                    "robot_s": 20.0,
                }
            ],
        },
        {
            "seed": 3,
            "status": "ERROR",
            "reason": "its worker process died",
            "robot_s": None,
            "wall_s": 1.0,
            "connections": [],
        },
    ]
    f = campaign_figures(rows)
    assert f["episodes"] == 3 and f["seeds"] == [1, 3]
    assert f["status_counts"] == {"ERROR": 1, "FAILURE": 1, "SUCCESS": 1}
    assert f["success"]["ok"] == 1 and f["connections"] == {
        "ok": 1,
        "total": 2,
        "rate": 0.5,
        "wilson95": [0.0945, 0.9055],
    }
    assert f["attempts_by_stage"] == {"grasp": {"mean": 2.0, "max": 3, "histogram": {"1": 1, "3": 1}}}
    assert f["robot_s_per_episode"] == {"n": 2, "median": 25.0, "p90": 29.0}
    assert [r["reason"] for r in f["failure_reasons"]] == ["P(good) = #", "its worker process died"]
    assert f["faults"] == {"bad_grasp:wire=W1": {"episodes": 2, "acted_in": 1}}
    assert f["per_wire"]["W1"]["total"] == 2


def test_a_last_line_cut_short_is_dropped_and_repaired(tmp_path):
    (tmp_path / "episodes.jsonl").write_text('{"seed": 0, "status": "SUCCESS"}\n{"seed": 1, "sta')
    assert [r["seed"] for r in read_episodes(tmp_path)] == [0]
    read_episodes(tmp_path, repair=True)
    assert (tmp_path / "episodes.jsonl").read_text() == '{"seed": 0, "status": "SUCCESS"}\n'


# -- the report -------------------------------------------------------------------------------


@TWENTY
def test_report_rebuilds_from_the_episodes(tmp_path, twenty):
    shutil.copytree(twenty["root"] / "two", tmp_path / "camp")
    (tmp_path / "camp" / "report.html").unlink()

    def report() -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "wiring_bt", "report", "camp"],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=120,
        )

    done = report()
    assert done.returncode == 0, done.stderr
    assert "wrote camp/report.html" in done.stdout
    assert (tmp_path / "camp" / "report.html").read_text() == (twenty["root"] / "two" / "report.html").read_text()
    before = json.loads((tmp_path / "camp" / "campaign.json").read_text())
    (tmp_path / "camp" / "campaign.json").unlink()  # the figures come from the episodes alone
    assert report().returncode == 0
    after = json.loads((tmp_path / "camp" / "campaign.json").read_text())
    assert after.pop("settings") == {"tree": "coin", "backend": "none", "scene": None, "faults": []}
    before.pop("settings")
    assert after == before
    missing = subprocess.run(
        [sys.executable, "-m", "wiring_bt", "report", "nowhere"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert missing.returncode == 2 and "no episodes.jsonl here" in missing.stderr


CHECK_SCRIPT = """
<script>
window.addEventListener('load', () => {
  const svgs = [...document.querySelectorAll('figure svg')];
  const sized = svgs.filter(s => { const b = s.getBoundingClientRect(); return b.width > 100 && b.height > 50; });
  const links = [...document.querySelectorAll('a[href^="runs/"]')].map(a => a.getAttribute('href'));
  const external = [...document.querySelectorAll('[src],link[href]')].length;
  const out = document.createElement('pre');
  out.id = 'check';
  out.textContent = JSON.stringify({svgs: svgs.length, sized: sized.length, links, external,
                                    rows: document.querySelectorAll('tr[id^="s"]').length});
  document.body.appendChild(out);
});
</script>
"""


@TWENTY
def test_the_report_renders_in_a_real_headless_browser(tmp_path, twenty):
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("Chromium is not installed (apt-get install chromium)")
    camp = twenty["root"] / "two"
    page = tmp_path / "report.html"
    page.write_text((camp / "report.html").read_text().replace("</body>", CHECK_SCRIPT + "</body>"))
    flags = [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        f"--user-data-dir={tmp_path / 'profile'}",
    ]
    dom = subprocess.run(
        [chromium, *flags, "--dump-dom", page.as_uri()], capture_output=True, text=True, timeout=120
    ).stdout
    found = re.search(r'<pre id="check">(.*?)</pre>', dom)
    assert found, dom[-2000:]
    check = json.loads(found.group(1).replace("&quot;", '"'))
    assert check["svgs"] >= 5 and check["sized"] == check["svgs"], check  # every plot laid out
    assert check["external"] == 0  # nothing fetched: self-contained
    assert check["rows"] == 20
    for href in check["links"]:  # every episode's record is where the page points
        assert (camp / href).is_file(), href
    shot = tmp_path / "shot.png"
    subprocess.run(
        [chromium, *flags, "--window-size=1200,2400", f"--screenshot={shot}", (camp / "report.html").as_uri()],
        capture_output=True,
        timeout=120,
    )
    import cv2

    image = cv2.imread(str(shot))
    assert image is not None and image.shape[:2] == (2400, 1200)
    red = (image[:, :, 2] > 150) & (image[:, :, 1] < 80) & (image[:, :, 0] < 80)  # the failure bars
    assert red.sum() > 2000
