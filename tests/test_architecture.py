"""The house rules of docs/architecture.md, read from the source itself (ast, no imports run):

- no import cycle among the modules of fleetctl, vehicle_sim, comms, missionfile, counting lazy
  (function-level) and type-only (``if TYPE_CHECKING:``) imports;
- the package rule: missionfile ← comms ← vehicle_sim, fleetctl; vehicle_sim never imports
  fleetctl, comms neither, missionfile none of them;
- the rooms: fleetctl/onboard (what runs on a boat) imports none of ground, sim, recording,
  evaluation; guidance imports no room;
- the onboard agent starts without the ``[ground]`` extra (no matplotlib, rich, foxglove, mcap);
- no module over 500 lines without a docstring that says why;
- no Zenoh configuration anywhere turns multicast scouting on.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

from _support import REPO, cli_env

PACKAGES = ("fleetctl", "vehicle_sim", "comms", "missionfile")
GROUND_ONLY = ("matplotlib", "rich", "foxglove", "mcap")
MAX_LINES = 500


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for f in sorted((REPO / pkg).rglob("*.py")):
            parts = list(f.relative_to(REPO).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The project module ``name`` names (a module, or the package holding the imported name)."""
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def imports_of(mod: str) -> set[str]:
    """Every project module ``mod`` imports, wherever the import stands (top, function, TYPE_CHECKING)."""
    f = MODULES[mod]
    tree = ast.parse(f.read_text(), str(f))
    is_pkg = f.name == "__init__.py"
    here = mod if is_pkg else mod.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here
                for _ in range(node.level - 1):
                    base = base.rpartition(".")[0]
                prefix = f"{base}.{node.module}" if node.module else base
            else:
                prefix = node.module or ""
            names = [f"{prefix}.{a.name}" for a in node.names] + [prefix]
        else:
            continue
        for n in names:
            r = _resolve(n)
            if r is not None and r != mod:
                found.add(r)
    # a package's __init__ is imported with any of its modules: not an edge of its own
    return {m for m in found if not (m in mod.split(".") and MODULES[m].name == "__init__.py" and mod.startswith(m + "."))}


GRAPH = {m: imports_of(m) for m in MODULES}


def _cycles() -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(GRAPH[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle() -> None:
    assert _cycles() == []


def _forbidden(prefixes: tuple[str, ...], banned: tuple[str, ...]) -> list[str]:
    return sorted(
        f"{m} imports {t}" for m, ts in GRAPH.items() if m.startswith(prefixes) for t in ts if t.startswith(banned)
    )


def test_the_package_rule() -> None:
    assert _forbidden(("missionfile",), ("comms", "vehicle_sim", "fleetctl")) == []
    assert _forbidden(("comms",), ("vehicle_sim", "fleetctl")) == []
    assert _forbidden(("vehicle_sim",), ("fleetctl",)) == []


def test_the_rooms() -> None:
    assert _forbidden(("fleetctl.onboard",), ("fleetctl.ground", "fleetctl.sim", "fleetctl.recording", "fleetctl.evaluation", "fleetctl.cli")) == []
    assert _forbidden(("fleetctl.guidance",), ("fleetctl.onboard", "fleetctl.ground", "fleetctl.sim", "fleetctl.recording", "fleetctl.evaluation")) == []
    assert _forbidden(("fleetctl.evaluation",), ("fleetctl.ground", "fleetctl.onboard", "fleetctl.cli")) == []


def test_the_onboard_agent_needs_no_ground_package() -> None:
    """`fleetctl agent` as a boat's computer runs it: its whole import, then its help, with the
    ground-only packages made unimportable (what a boat without the [ground] extra has)."""
    code = (
        "import sys\n"
        f"for name in {GROUND_ONLY!r}: sys.modules[name] = None  # ImportError on import\n"
        "from fleetctl.cli import main\n"
        "try:\n"
        "    main(['agent', '--help'])\n"
        "except SystemExit as e:\n"
        "    assert e.code == 0, e.code\n"
        "bad = sorted(m for m in sys.modules if m.startswith(('fleetctl.ground', 'fleetctl.sim', 'fleetctl.recording', 'fleetctl.evaluation')))\n"
        "assert not bad, bad\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=cli_env(), cwd=REPO)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "--mavlink" in r.stdout


def test_modules_stay_small_or_say_why() -> None:
    long = []
    for m, f in MODULES.items():
        n = len(f.read_text().splitlines())
        if n > MAX_LINES:
            doc = ast.get_docstring(ast.parse(f.read_text())) or ""
            if "Why this module is long" not in doc:
                long.append(f"{f.relative_to(REPO)}: {n} lines")
    assert long == []


def test_no_zenoh_config_turns_multicast_scouting_on() -> None:
    import re

    # the project hook's own pattern, spelt so that this line does not match it
    pat = re.compile("multi" "cast" r".{0,60}" "tr" "ue", re.IGNORECASE)
    hits = []
    for ext in ("*.py", "*.yaml", "*.json5"):
        for f in REPO.rglob(ext):
            if ".venv" in f.parts or "runs" in f.parts:
                continue
            for i, line in enumerate(f.read_text(errors="ignore").splitlines(), 1):
                if pat.search(line):
                    hits.append(f"{f.relative_to(REPO)}:{i}")
    assert not hits, hits
