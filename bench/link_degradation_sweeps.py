"""docs/link-degradation.md's sweep tables: experiment 2 under each network condition, N runs a
cell in the decentralised batch (each boat on its own view), beside the HIL flights.

    .venv/bin/python bench/link_degradation_sweeps.py [--runs 200] [--root runs/linkdeg] [--reuse] [--doc docs/link-degradation.md]

Runs five `fleetctl sweep`s of configs/paper/exp2_path_following.yaml (dropout 0–70 %, latency
0–1000 ms with and without 50 ms jitter, Gilbert–Elliott bursts, range, partition length) into
``--root``/<name>/ (``--reuse``: read folders already there), then rewrites the part of the doc
between the markers ``<!-- sweeps: begin -->`` and ``<!-- sweeps: end -->``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path as FsPath

import numpy as np

sys.path.insert(0, str(FsPath(__file__).resolve().parent.parent))
from fleetctl.sim.sweep import summarise_cell  # noqa: E402

REPO = FsPath(__file__).resolve().parent.parent
MISSION = "configs/paper/exp2_path_following.yaml"
PARTS = ",".join(f"[{{from_s: 20, to_s: {20 + L}, groups: [[1, 2], [3, 4]]}}]" for L in (2, 5, 10, 20, 40))
SWEEPS: dict[str, tuple[str, list[str]]] = {
    "dropout": ("Dropout (Bernoulli per message and link)", ["network.dropout=0,0.1,0.2,0.3,0.4,0.5,0.6,0.7"]),
    "latency": ("Latency and jitter", ["network.latency_ms=0,100,200,300,500,750,1000", "network.jitter_ms=0,50"]),
    "burst": ("Burst loss (Gilbert–Elliott, loss 1 in the bad state)", ["network.burst.p_good_to_bad=0.01,0.05,0.1,0.2", "network.burst.p_bad_to_good=0.3,0.1"]),
    "range": ("Radio range", ["network.range_m=8,10,12,15,20,30"]),
    "partition": ("Partition {1, 2} | {3, 4} from 20 s, by its length", [f"network.partitions={PARTS}"]),
}
# the HIL flights of the table above (bench/link_degradation.py --speedup 5, one flight each):
# (sweep, values) → (cross-track RMS m, collisions, closest approach m)
HIL = {
    ("dropout", (0,)): (0.066, 0, 6.700),
    ("dropout", (0.2,)): (0.056, 0, 6.720),
    ("dropout", (0.3,)): (0.089, 0, 6.801),
    ("dropout", (0.5,)): (0.150, 0, 6.755),
    ("latency", (200, 50)): (0.098, 0, 6.724),
    ("burst", (0.05, 0.3)): (0.183, 0, 6.735),
    ("range", (30,)): (0.071, 0, 6.767),
    ("partition", (20,)): (0.059, 5, 5.314),
}
BEGIN, END = "<!-- sweeps: begin -->", "<!-- sweeps: end -->"


def run(root: FsPath, runs: int, reuse: bool) -> dict[str, dict]:
    docs = {}
    for name, (_title, sets) in SWEEPS.items():
        out = root / name
        if not (reuse and (out / "sweep.json").exists()):
            cmd = [sys.executable, "-m", "fleetctl", "sweep", MISSION, "--runs", str(runs), "--information", "own", "--out", str(out)]
            for s in sets:
                cmd += ["--set", s]
            print(" ".join(cmd), file=sys.stderr)
            subprocess.run(cmd, check=True, cwd=REPO, stdout=subprocess.DEVNULL)
        docs[name] = doc = json.loads((out / "sweep.json").read_text())
        for c in doc["cells"]:  # the summaries from the runs, by this version's statistics
            c["metrics"] = summarise_cell({k: np.array([np.nan if x is None else x for x in v], float) for k, v in c["per_run"].items()})
        replot(out, doc)
    return docs


def replot(out: FsPath, doc: dict) -> None:
    """A figure per swept key from sweep.json (a folder whose figures were not written)."""
    from fleetctl.sim.sweep import Cell, Sweep
    from fleetctl.sim.sweep_report import plot_key

    cells = [Cell(c["values"], None) for c in doc["cells"]]  # type: ignore[arg-type]
    sw = Sweep(cells=cells, keys=doc["keys"], runs=doc["runs_per_cell"], information=[c["information"] for c in doc["cells"]],
               per_run=[], summary=[c["metrics"] for c in doc["cells"]], wall_time_s=doc["wall_time_s"], workers=doc["workers"], units=doc["units"])
    for key in doc["keys"]:
        plot_key(out, sw, key)


def _ci(m: dict, nd: int = 3) -> str:
    if m is None or m.get("mean") is None:
        return "—"
    lo, hi = m["ci95"]
    return f"{m['mean']:.{nd}f} ({lo:.{nd}f}–{hi:.{nd}f})" if lo is not None else f"{m['mean']:.{nd}f}"


def _label(name: str, values: dict) -> tuple[str, tuple]:
    v = list(values.values())
    if name == "partition":
        part = v[0][0]
        return f"{part['to_s'] - part['from_s']:g} s", (part["to_s"] - part["from_s"],)
    if name == "dropout":
        return f"{v[0] * 100:g} %", (v[0],)
    if name == "latency":
        return f"{v[0]:g} ms ± {v[1]:g}", (v[0], v[1])
    if name == "burst":
        p, q = v
        return f"p(g→b) {p:g}, p(b→g) {q:g} (mean loss {p / (p + q) * 100:.0f} %)", (p, q)
    return f"{v[0]:g} m", (v[0],)


def table(name: str, doc: dict) -> list[str]:
    title = SWEEPS[name][0]
    lines = [
        f"### {title}", "",
        f"`fleetctl sweep {MISSION} " + " ".join(f"--set '{s}'" if "{" in s else f"--set {s}" for s in SWEEPS[name][1])
        + f" --runs {doc['runs_per_cell']} --information own` ({doc['wall_time_s']:.0f} s, {doc['workers']} workers)", "",
        "| condition | P(entry into 2η) | collisions / run | closest approach [m] | cross-track RMS [m] | RMS 5–95 % | convergence [s] | delivered | HIL (RMS, collisions, closest) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for c in doc["cells"]:
        label, key = _label(name, c["values"])
        m = c["metrics"]
        rms = np.asarray([v for v in c["per_run"]["cross_track_rms_m"] if v is not None], float)
        lo, hi = (np.percentile(rms, [5, 95]) if rms.size else (np.nan, np.nan))
        hil = HIL.get((name, key))
        if hil is not None:
            inside = "inside" if lo <= hil[0] <= hi else ("above" if hil[0] > hi else "below")
            hil_s = f"{hil[0]:.3f} ({inside}), {hil[1]}, {hil[2]:.2f}"
        else:
            hil_s = ""
        lines.append(
            f"| {label} | {_ci(m['p_collision'])} | {_ci(m['collisions'], 2)} | {_ci(m['min_pair_distance_m'], 2)} | "
            f"{_ci(m.get('cross_track_rms_m'))} | {lo:.3f}–{hi:.3f} | {_ci(m.get('convergence_time_s'), 1)} | "
            f"{m['delivered_share']['mean']:.3f} | {hil_s} |"
        )
    lines.append("")
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--root", default=str(REPO / "runs" / "linkdeg"))
    ap.add_argument("--reuse", action="store_true", help="read sweep folders already in --root")
    ap.add_argument("--doc", default=str(REPO / "docs" / "link-degradation.md"))
    args = ap.parse_args()
    docs = run(FsPath(args.root), args.runs, args.reuse)
    body = [BEGIN, ""]
    for name in SWEEPS:
        body += table(name, docs[name])
    body.append(END)
    doc = FsPath(args.doc)
    text = doc.read_text()
    a, b = text.index(BEGIN), text.index(END) + len(END)
    doc.write_text(text[:a] + "\n".join(body) + text[b:])
    print(f"wrote {doc}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
