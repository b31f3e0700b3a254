"""Each mission key declared once (missionfile.fields.key): the dataclass default, the parser and
docs/mission-file.md all come from that declaration."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import pytest
from _support import REPO, cli_env

from missionfile import ConfigError, parse_mission
from missionfile.fields import Key, sync_doc
from missionfile.schema import KEY_SECTIONS, PathSpec

MINIMAL = {"fleet": {"count": 2}, "path": {"kind": "course", "course_deg": 0}}


def _section(mission: object, name: str) -> object:
    for part in name.split("."):
        mission = getattr(mission, part)
    return mission


def test_the_doc_is_what_the_declarations_say() -> None:
    doc = (REPO / "docs/mission-file.md").read_text(encoding="utf-8")
    assert sync_doc(doc, KEY_SECTIONS) == doc, "docs/mission-file.md is stale: fleetctl schema --write-doc docs/mission-file.md"


def test_an_empty_section_parses_to_the_declared_defaults() -> None:
    """What the parser gives for a key left out is the dataclass's own default: no second copy."""
    m = parse_mission(MINIMAL)
    for name, cls in KEY_SECTIONS:
        if name in ("network.burst", "area"):
            continue  # null unless given
        assert _section(m, name) == cls(), name
    assert PathSpec(kind="waypoints").turn_radius_m == 10.0  # once 0.0 in the dataclass and 10.0 in the parser


@pytest.mark.parametrize("name,cls", KEY_SECTIONS)
def test_every_declared_bound_is_enforced(name: str, cls: type) -> None:
    """Each key pushed just past each of its declared bounds is refused, naming the key."""
    checked = 0
    for f in dataclasses.fields(cls):
        k: Key | None = f.metadata.get("key")
        if k is None or k.kind != "float":
            continue
        yaml_name = k.yaml or f.name
        for bound, step in (("gt", 0.0), ("ge", -1e-6), ("lt", 0.0), ("le", 1e-6)):
            v = getattr(k, bound)
            if v is None:
                continue
            bad = v + (step if bound in ("ge", "le") else 0.0)
            raw = json.loads(json.dumps(MINIMAL))
            node = raw
            for part in name.split("."):
                node = node.setdefault(part, {})
            if name == "network.burst":
                node.update({"p_good_to_bad": 0.1, "p_bad_to_good": 0.5})
            if name == "area":  # an area needs a polygon (and a home: it is in degrees)
                node.setdefault("keep_out", [[[44.40, 8.94], [44.40, 8.95], [44.41, 8.95]]])
                raw["home"] = {"lat": 44.4, "lon": 8.9}
            node[yaml_name] = bad
            with pytest.raises(ConfigError) as e:
                parse_mission(raw)
            assert f"{name}.{yaml_name}" in str(e.value), str(e.value)
            checked += 1
    floats = [f for f in dataclasses.fields(cls) if "key" in f.metadata and f.metadata["key"].kind == "float"]
    assert not floats or checked > 0


def test_angles_are_degrees_in_the_file_and_radians_in_the_code() -> None:
    m = parse_mission({**MINIMAL, "guidance": {"approach_angle_deg": 45}, "disturbance": {"current": {"direction_deg": 90}}})
    assert math.isclose(m.guidance.approach_angle_rad, math.pi / 4)
    assert math.isclose(m.disturbance.current.direction_rad, math.pi / 2)


def test_fleetctl_schema_lists_every_key() -> None:
    r = subprocess.run([sys.executable, "-m", "fleetctl", "schema", "--json"], capture_output=True, text=True, timeout=60,
                       env=cli_env(), cwd=REPO)
    assert r.returncode == 0, r.stderr
    table = json.loads(r.stdout)
    assert [r["key"] for r in table["guidance"]][:2] == ["speed_mps", "k_rho"]
    declared = sum(1 for _, cls in KEY_SECTIONS for f in dataclasses.fields(cls) if "key" in f.metadata)
    assert sum(len(v) for v in table.values()) == declared > 60
