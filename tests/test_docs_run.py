"""The docs' commands, run as written.

docs/deployment.md: every ```sh block is one terminal, run in the page's order in a folder that
holds the repository's `configs/`, with `.venv/bin` on PATH (as the page says), and no other
flag: the router and each boat's terminal stay up (each waited for until it printed READY, as a
person would), the supervisor's is waited for: 4 boats, states delivered, 0 entries, exit 0.
Then `fleetctl plan` for three hosts and a ground host, flown in network namespaces. README.md:
each command line of its blocks, as written (the few that take minutes are named and left to
docs/benchmarks.md). Every `--help` that takes several boats names the `:::` grammar, and
docs/mission-file.md's required keys are the parser's.
"""

from __future__ import annotations

import os
import re
import shlex
import signal
import subprocess
import time
from pathlib import Path

import pytest
from _support import REPO, assert_flown, cli_env, failures_but_the_rig, summaries
from test_deploy_netns import hosts  # noqa: F401  (the namespace hosts fixture)

BIN = REPO / ".venv" / "bin"


def sh_blocks(md: Path) -> list[str]:
    """The ```sh blocks of a page, in order."""
    return re.findall(r"^```sh\n(.*?)^```", md.read_text(encoding="utf-8"), flags=re.S | re.M)


def commands(block: str) -> list[str]:
    """A block's commands: ``\\``-continued lines joined, comments and blank lines dropped."""
    text = block.replace("\\\n", " ")
    return [ln.split("  #")[0].strip() for ln in text.splitlines() if ln.strip() and not ln.strip().startswith("#")]


def env_with_venv() -> dict[str, str]:
    env = cli_env()
    env["PATH"] = f"{BIN}{os.pathsep}{env.get('PATH', '')}"
    env.pop("VIRTUAL_ENV", None)
    return env


@pytest.fixture
def workdir(tmp_path: Path) -> Path:
    """A folder like a checkout for the commands (configs/ from the repository), runs/ inside it."""
    (tmp_path / "configs").symlink_to(REPO / "configs")
    (tmp_path / ".venv").symlink_to(REPO / ".venv")
    return tmp_path


class Terminals:
    """Blocks run each in its own bash, its own session; ended by their process group (ours)."""

    def __init__(self, cwd: Path, prefix: list[str] | None = None) -> None:
        self.cwd, self.prefix, self.open = cwd, prefix or [], []

    def start(self, name: str, script: str) -> tuple[subprocess.Popen, Path]:
        log = self.cwd / f"{name}.log"
        p = subprocess.Popen([*self.prefix, "bash", "-c", script], cwd=self.cwd, env=env_with_venv(), stdout=log.open("wb"),
                             stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
        self.open.append(p)
        return p, log

    def wait_ready(self, p: subprocess.Popen, log: Path, count: int, timeout_s: float = 40.0) -> None:
        end = time.time() + timeout_s
        while time.time() < end:
            text = log.read_text(errors="replace")
            if text.count("READY") >= count:
                return
            assert p.poll() is None, f"{log.name} ended (code {p.returncode}): {text[-1500:]}"
            time.sleep(0.1)
        raise AssertionError(f"{log.name}: not READY after {timeout_s:g} s: {log.read_text(errors='replace')[-1500:]}")

    def end(self) -> None:
        """SIGTERM to each terminal's process group (a block's `&` children too, whether its
        bash is still there or not), SIGKILL to what is left after 8 s."""
        for p in self.open:
            _killpg(p.pid, signal.SIGTERM)
        deadline = time.time() + 8
        while time.time() < deadline and any(_group_alive(p.pid) for p in self.open):
            for p in self.open:
                p.poll()
            time.sleep(0.1)
        for p in self.open:
            _killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=5)


def _killpg(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except ProcessLookupError:
        pass


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
        return True
    except ProcessLookupError:
        return False


def _fly_blocks(term: Terminals, blocks: list[tuple[str, str]], run: Path) -> dict:
    """Start every terminal block but the supervisor's, each once READY, then the supervisor's;
    returns its summary once it exited 0 with every other terminal still up."""
    sup = [b for _, b in blocks if "fleetctl mission" in b]
    assert len(sup) == 1, "one supervisor block"
    started = []
    try:
        for name, block in blocks:
            if block is sup[0]:
                continue
            p, log = term.start(name, block)
            term.wait_ready(p, log, len(re.findall(r"vehicle-sim|vehicle_sim\.multi|fleetctl agent|comms\.router", block)))
            started.append((p, log))
        p, log = term.start("supervisor", sup[0])
        try:
            p.wait(timeout=120)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"supervisor still running after 120 s: {log.read_text()[-2000:]}") from None
        text = log.read_text(errors="replace")
        # the doc's commands are the subject: a rig check's verdict alone (a loaded host) still
        # flew them, and _assert_flew asserts the flight
        flown = summaries(run)
        assert_flown(p.returncode, flown[0] if flown else {}, text)
        for q, qlog in started:  # up, or (a boat's terminal) its agent quit when the supervisor said so
            assert q.poll() in (None, 0), f"{qlog.name} failed: {qlog.read_text(errors='replace')[-1500:]}"
    finally:
        term.end()
    return flown[0]


def _assert_flew(s: dict, n: int = 4) -> None:
    assert s["partial"] is False and not failures_but_the_rig(s) and not s["lost_boats"], s["failures"]
    assert sorted(map(int, s["setpoints"]["per_boat"])) == list(range(1, n + 1))
    assert s["collisions"] == 0 and s["min_pair_distance_m"] > 6.0 and s["path_progress"] > 0.95
    net = s["network"]
    assert net["invalid_payloads"] == 0 and net["sent"] > 0 and net["delivered"] >= 0.95 * net["sent"], net


def test_deployment_doc_flies_as_written(workdir: Path) -> None:
    blocks = sh_blocks(REPO / "docs" / "deployment.md")
    assert len(blocks) >= 6
    s = _fly_blocks(Terminals(workdir), [(f"block{k}", b) for k, b in enumerate(blocks)], workdir / "runs" / "deployment")
    _assert_flew(s)


def test_doc_commands_are_the_plan() -> None:
    """The page's boat and ground commands are what `fleetctl plan` prints for its mission."""
    doc = {c.rstrip(" &") for b in sh_blocks(REPO / "docs" / "deployment.md") for c in commands(b)}
    r = subprocess.run([str(BIN / "fleetctl"), "plan", "configs/deployment.yaml"], cwd=REPO, env=env_with_venv(),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert {c for c in commands(r.stdout)} == doc


def test_deployment_plan_flies_in_namespaces(tmp_path: Path, hosts: dict[str, str], workdir: Path) -> None:
    """`fleetctl plan --ground --hosts` for the namespace hosts of tests/test_deploy_netns.py:
    each host's commands as printed, in its namespace."""
    from test_deploy_netns import ROUTER_IP

    r = subprocess.run([str(BIN / "fleetctl"), "plan", "configs/deployment.yaml", "--ground", ROUTER_IP, "--hosts", "a=1,2", "b=3", "c=4"],
                       cwd=workdir, env=env_with_venv(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    blocks, term = [], Terminals(workdir)
    for part in r.stdout.strip().split("\n\n"):
        head = part.splitlines()[0]
        host = "g" if head.startswith("# ground") else head.split()[2]
        cmds = commands(part)
        ns = ["ip", "netns", "exec", hosts[host]]
        if host == "g":  # the fleet's certificates then the router in one terminal, the supervisor in its own
            blocks += [(f"{host}0", " && ".join(shlex.join(ns) + " " + c for c in cmds[:-1])), (f"{host}1", shlex.join(ns) + " " + cmds[-1])]
        else:
            blocks.append((host, " & ".join(shlex.join(ns) + " " + c for c in cmds)))
    assert len(blocks) == 5, r.stdout
    s = _fly_blocks(term, blocks, workdir / "runs" / "deployment")
    _assert_flew(s)


# ------------------------------------------------------------------------------------------
# README.md
# ------------------------------------------------------------------------------------------
# commands that take minutes on two cores, or would run the suite inside itself: their figures
# and commands are in docs/benchmarks.md and the Makefile
NOT_HERE = {
    "make test": "the test suite itself",
    "make mission": "installs the venv first; its command is `fleetctl mission configs/paper/exp2... --lockstep` below",
    "configs/scale_64.yaml": "64 boats at 1x: minutes (docs/benchmarks.md, \"Big fleets at 1x\")",
    "--gcs udpout": "the flight of the line above in real time, for a ground station to watch: 40 s of the suite; "
                    "tests/ground/test_mission_hil.py::test_ctrl_c_external_autopilot_and_gcs_forwarding flies --gcs",
    "--runs 1000": "5000 runs: docs/benchmarks.md",
}
README_COMMANDS = [c for b in sh_blocks(REPO / "README.md") for c in commands(b)]


@pytest.mark.parametrize("cmd", README_COMMANDS)
def test_readme_command_runs_as_written(cmd: str, workdir: Path) -> None:
    for key, why in NOT_HERE.items():
        if key in cmd:
            pytest.skip(f"not run here: {why}")
    if "vehicle-sim" in cmd:  # runs until stopped: READY, then a clean exit on SIGTERM
        term = Terminals(workdir)
        p, log = term.start("readme", cmd)
        try:
            term.wait_ready(p, log, 1, timeout_s=30)
        finally:
            term.end()
        return
    r = subprocess.run(["bash", "-c", cmd], cwd=workdir, env=env_with_venv(), capture_output=True, text=True, timeout=100)
    assert r.returncode == 0, (r.stdout[-1500:], r.stderr[-1500:])
    if " mission " in f" {cmd} " or "simulate" in cmd:
        assert "collisions 0" in r.stdout, r.stdout
    if "mission" in cmd and "plan" not in cmd:
        m = re.search(r"network delivered (\d+)/(\d+)", r.stdout)
        assert m and int(m[1]) > 0, r.stdout


def test_every_help_that_takes_several_boats_names_the_grammar() -> None:
    for cmd in (["fleetctl", "agent", "--help"], ["vehicle-sim", "--help"], ["python", "-m", "vehicle_sim.multi", "--help"]):
        r = subprocess.run([str(BIN / cmd[0]), *cmd[1:]], cwd=REPO, env=env_with_venv(), capture_output=True, text=True, timeout=60)
        assert r.returncode == 0 and ":::" in r.stdout, (cmd, r.stdout[-800:])


# ------------------------------------------------------------------------------------------
# docs/mission-file.md: the required keys are the parser's
# ------------------------------------------------------------------------------------------
def _mission_variants() -> dict[str, dict]:
    """Full missions (optional keys included), one per path kind and start kind worth probing."""
    base = {"name": "x", "seed": 1, "duration_s": 30, "fleet": {"count": 2, "start": {"kind": "parallel", "spacing_m": 8}}}
    paths = {
        "polynomial": {"kind": "polynomial", "x": [0, 10], "y": [0, 5]},
        "line": {"kind": "line", "start_m": [0, 0], "end_m": [0, 20]},
        "arc": {"kind": "arc", "center_m": [0, 0], "radius_m": 50, "start_deg": 0, "sweep_deg": 30},
        "waypoints": {"kind": "waypoints", "points_m": [[0, 0], [0, 20], [20, 20]], "turn_radius_m": 10},
        "course": {"kind": "course", "course_deg": 90},
    }
    out = {f"path.kind: {k}": {**base, "path": p} for k, p in paths.items()}
    out["fleet.start.kind: explicit"] = {
        **base, "path": paths["line"],
        "fleet": {"count": 2, "start": {"kind": "explicit", "positions_m": [[0, 0], [0, 9]], "headings_deg": [90, 90]}},
    }
    return out


def _required_by_parser(tmp_path: Path) -> dict[str, set[str]]:
    """Per variant, every key whose removal the parser refuses, naming it (or a key below it)."""
    import copy

    import yaml

    from missionfile import ConfigError, load_mission

    def refusal(doc: dict) -> str | None:
        f = tmp_path / "probe.yaml"
        f.write_text(yaml.safe_dump(doc))
        try:
            load_mission(str(f))
        except ConfigError as exc:
            return str(exc)
        return None

    def key_paths(d: dict, pre: str = ""):
        for k, v in d.items():
            yield pre + k
            if isinstance(v, dict):
                yield from key_paths(v, f"{pre}{k}.")

    out = {}
    for name, doc in _mission_variants().items():
        assert refusal(doc) is None, (name, refusal(doc))
        req = set()
        for key in key_paths(doc):
            d = copy.deepcopy(doc)
            *parents, last = key.split(".")
            node = d
            for p in parents:
                node = node[p]
            del node[last]
            why = refusal(d)
            m = re.match(r".*?: ([\w.]+)(?:\[\d+\])?: ", why or "")  # the key the refusal names
            if m and (m[1] == key or m[1].startswith(key + ".")):
                req.add(key)
        out[name] = req
    return out


def test_mission_file_doc_marks_the_parsers_required_keys(tmp_path: Path) -> None:
    text = (REPO / "docs" / "mission-file.md").read_text(encoding="utf-8")
    section = text.split("## Required keys", 1)[1].split("\n## ", 1)[0]
    common: set[str] = set()
    per: dict[str, set[str]] = {}
    for line in section.splitlines():
        if not line.startswith("- "):
            continue
        ctx = re.match(r"- `([\w.]+: \w+)`: (.*)", line)
        if ctx:
            per[ctx[1]] = set(re.findall(r"`([\w.]+)`", ctx[2]))
        else:
            common |= set(re.findall(r"`([\w.]+)`", line))
    parser = _required_by_parser(tmp_path)
    assert set(per) == set(parser)
    for name, req in parser.items():
        doc = common | per[name] | (per["path.kind: line"] if name.startswith("fleet.") else set())  # that variant flies a line
        assert req == doc, (name, sorted(req), sorted(doc))
