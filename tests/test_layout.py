"""The architecture rule: vehicle_sim never imports fleetctl; comms imports neither."""

import ast

import pytest

from _support import REPO


def imported_top_levels(pkg: str) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for f in (REPO / pkg).rglob("*.py"):
        names: set[str] = set()
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.Import):
                names |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names.add(node.module.split(".")[0])
        out[str(f.relative_to(REPO))] = names
    return out


@pytest.mark.parametrize("pkg,forbidden", [("vehicle_sim", {"fleetctl"}), ("comms", {"fleetctl", "vehicle_sim"}), ("missionfile", {"fleetctl", "vehicle_sim", "comms"})])
def test_dependency_rule(pkg: str, forbidden: set[str]) -> None:
    bad = {f: sorted(names & forbidden) for f, names in imported_top_levels(pkg).items() if names & forbidden}
    assert not bad, f"{pkg} must not import {sorted(forbidden)}: {bad}"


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
