"""The link-degradation suite of the mission issue: the paper's experiment 2 flown over MAVLink
and Zenoh (``fleetctl mission``, accelerated) under each network condition, tabulated into
docs/link-degradation.md with the command that made it.

    .venv/bin/python bench/link_degradation.py [--speedup 5] [--out runs/link-degradation]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parent.parent
BASE = REPO / "configs/paper/exp2_path_following.yaml"

CONDITIONS: list[tuple[str, dict]] = [
    ("dropout 0 %", {"dropout": 0.0}),
    ("dropout 20 %", {"dropout": 0.2}),
    ("dropout 30 %", {"dropout": 0.3}),
    ("dropout 50 %", {"dropout": 0.5}),
    ("latency 200 ms ± 50 ms", {"latency_ms": 200, "jitter_ms": 50}),
    ("burst loss (GE 0.05 / 0.3)", {"burst": {"p_good_to_bad": 0.05, "p_bad_to_good": 0.3}}),
    ("range 30 m", {"range_m": 30}),
    ("partition 20 s ({1,2} vs {3,4})", {"partitions": [{"from_s": 20, "to_s": 40, "groups": [[1, 2], [3, 4]]}]}),
]


def run(label: str, network: dict, out: Path, speedup: float) -> dict:
    raw = yaml.safe_load(BASE.read_text())
    raw["network"] = network
    raw["name"] = "exp2-" + label.split()[0]
    cfg = out / f"{len(list(out.glob('*.yaml'))):02d}.yaml"
    cfg.write_text(yaml.safe_dump(raw, sort_keys=False))
    run_dir = out / cfg.stem
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "fleetctl", "mission", str(cfg), "--speedup", str(speedup), "--out", str(run_dir)],
                       capture_output=True, text=True, cwd=REPO, timeout=600)
    s = json.loads((run_dir / "summary.json").read_text())
    return {"label": label, "exit": r.returncode, "wall_s": time.perf_counter() - t0, "config": str(cfg.relative_to(REPO)) if cfg.is_relative_to(REPO) else str(cfg), **s}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--speedup", type=float, default=5.0)
    ap.add_argument("--out", default=str(REPO / "runs/link-degradation"))
    ap.add_argument("--doc", default=str(REPO / "docs/link-degradation.md"))
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for label, net in CONDITIONS:
        r = run(label, net, out, args.speedup)
        rows.append(r)
        n = r["network"]
        print(f"{label:34s} exit {r['exit']} xt_rms {r['centroid_cross_track_rms_m']} min_d {r['min_pair_distance_m']} coll {r['collisions']} conv {r['convergence_time_s']} delivered {n['delivered']}/{n['sent']} ({r['wall_s']:.0f} s wall)", flush=True)
    (out / "results.json").write_text(json.dumps(rows, indent=1, default=str))
    lines = [
        "# Link degradation",
        "",
        "The paper's experiment 2 (`configs/paper/exp2_path_following.yaml`: 4 boats, the quasi-sinusoid)",
        "flown by `fleetctl mission` — one `vehicle-sim` and one agent process per boat, MAVLink over UDP,",
        "the fleet's states over Zenoh — with the mission's `network:` section set to each condition. The",
        "degradation is applied on receipt, per directed link (comms/degradation.py); times are emulated.",
        "",
        f"Made by: `.venv/bin/python bench/link_degradation.py --speedup {args.speedup:g}` "
        f"({time.strftime('%Y-%m-%d')}, this 2-core machine; one run per condition, mission seed 7).",
        "",
        "| condition | cross-track RMS [m] | cross-track max [m] | min distance [m] | collisions | convergence [s] | delivered / sent | latency p50 / p99 [ms] | progress | exit |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        n = r["network"]
        lines.append(
            f"| {r['label']} | {_f(r['centroid_cross_track_rms_m'])} | {_f(r['centroid_cross_track_max_m'])} | {_f(r['min_pair_distance_m'])} | "
            f"{r['collisions']} | {_f(r['convergence_time_s'], 1)} | {n['delivered']} / {n['sent']} | "
            f"{_f(n.get('latency_p50_ms'), 0)} / {_f(n.get('latency_p99_ms'), 0)} | {_f(r['path_progress'], 2)} | {r['exit']} |"
        )
    lines += ["", "Exit 1 means the run counted as failed (the reasons are in each run's summary.json `failures`).", ""]
    doc = Path(args.doc)
    text = doc.read_text() if doc.exists() else ""
    marker = "<!-- generated table above; notes below are written by hand -->"
    notes = text.split(marker, 1)[1] if marker in text else "\n"
    doc.write_text("\n".join(lines) + "\n" + marker + notes)


def _f(v, nd: int = 3) -> str:
    return "n/a" if v is None else f"{v:.{nd}f}"


if __name__ == "__main__":
    main()
