"""The Monte Carlo folder: table.json, table.md (our rows beside the paper's Table I),
table.png (μc ± σc against σd, ours and the paper's) and index.html (both in one page)."""

from __future__ import annotations

from pathlib import Path as FsPath
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from fleetctl.recording.run_folder import _jsonable, resolved_mission, versions  # noqa: E402
from fleetctl.sim.montecarlo import PAPER_TABLE1, Table, paper_row  # noqa: E402
from missionfile import Mission  # noqa: E402
from missionfile.files import write_json_atomic


def table_doc(table: Table, mission: Mission, *, command: str) -> dict[str, Any]:
    """Everything table.json holds: the rows, the paper's rows, the protocol's settings."""
    runs = int(table.collisions.size)
    return {
        "rows": [r.as_dict() for r in table.rows],
        "paper": [{"sigma_d": s, "runs": 1000, "mean_collisions": m, "std_collisions": sd} for s, (m, sd) in PAPER_TABLE1.items()],
        "mission_name": mission.name,
        "mission_file": mission.source,
        "seed": mission.seed,
        "inner": mission.swarm.inner,
        "noise_period_s": mission.disturbance.noise_period_s,
        "physics_dt_s": mission.vehicle.physics_dt_s,
        "guidance_rate_hz": mission.guidance.rate_hz,
        "duration_s": mission.duration_s,
        "boat_model": mission.vehicle.model,
        "total_runs": runs,
        "chunk_runs": table.chunk_runs,
        "wall_time_s": round(table.wall_time_s, 3),
        "runs_per_s": round(runs / table.wall_time_s, 1) if table.wall_time_s > 0 else None,
        "command": command,
        "versions": versions(),
        "mission": resolved_mission(mission),
    }


def _fmt(v: float | None, nd: int = 3) -> str:
    return "—" if v is None else f"{v:.{nd}f}"


def table_markdown(table: Table, mission: Mission) -> str:
    """Our Table I beside the paper's, as a markdown table."""
    lines = [
        f"Table I, {mission.name}: inner model `{mission.swarm.inner}`, noise period "
        f"{mission.disturbance.noise_period_s:g} s, physics step {mission.vehicle.physics_dt_s:g} s, seed {mission.seed}",
        "",
        "| σd | runs | μc | σc | max | share with collision | mean min distance [m] | paper μc | paper σc |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in table.rows:
        pr = paper_row(r.sigma_d)
        lines.append(
            f"| {r.sigma_d:g} | {r.runs} | {r.mean_collisions:.3f} | {r.std_collisions:.3f} | {r.max_collisions} | "
            f"{r.share_with_collision:.3f} | {r.mean_min_pair_distance_m:.2f} | "
            f"{_fmt(pr[0] if pr else None)} | {_fmt(pr[1] if pr else None)} |"
        )
    return "\n".join(lines) + "\n"


def plot_table(out: FsPath, table: Table, mission: Mission) -> FsPath:
    """μc ± σc against σd, ours and the paper's Table I."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    s = np.array([r.sigma_d for r in table.rows])
    mu = np.array([r.mean_collisions for r in table.rows])
    sd = np.array([r.std_collisions for r in table.rows])
    ax.errorbar(s, mu, yerr=sd, fmt="o-", capsize=4, color="tab:blue", label=f"ours (inner model {mission.swarm.inner}, {table.rows[0].runs} runs/set)")
    ps = np.array(list(PAPER_TABLE1))
    pm, psd = np.array([v[0] for v in PAPER_TABLE1.values()]), np.array([v[1] for v in PAPER_TABLE1.values()])
    ax.errorbar(ps + 0.002, pm, yerr=psd, fmt="s--", capsize=4, color="tab:red", label="paper, Table I (1000 runs/set)")
    ax.set_xlabel("σd  [m per draw; current intensity |N(0, σd)| m/s]")
    ax.set_ylabel("collisions per run  μc ± σc")
    ax.set_title(f"Table I: {mission.name}, noise period {mission.disturbance.noise_period_s:g} s", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left")
    fig.tight_layout()
    path = out / "table.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_table(out: FsPath, table: Table, mission: Mission, *, command: str) -> dict[str, FsPath]:
    """Write table.json, table.md and table.png into ``out`` (created if needed)."""
    out.mkdir(parents=True, exist_ok=True)
    js = out / "table.json"
    write_json_atomic(js, _jsonable(table_doc(table, mission, command=command)), indent=2)  # never a half-written table
    md = out / "table.md"
    md.write_text(table_markdown(table, mission), encoding="utf-8")
    png = plot_table(out, table, mission)
    return {"json": js, "md": md, "png": png, "html": write_table_page(out, table, mission, png)}


def write_table_page(out: FsPath, table: Table, mission: Mission, png: FsPath) -> FsPath:
    """index.html: our rows beside the paper's and the figure, one self-contained page."""
    from fleetctl.recording.html_report import write_index_html

    columns = ["σd", "runs", "μc", "σc", "max", "share with collision", "mean min distance [m]", "paper μc", "paper σc"]
    rows = []
    for r in table.rows:
        pr = paper_row(r.sigma_d)
        rows.append([f"{r.sigma_d:g}", r.runs, r.mean_collisions, r.std_collisions, r.max_collisions, r.share_with_collision,
                     r.mean_min_pair_distance_m, pr[0] if pr else None, pr[1] if pr else None])
    notes = [table_markdown(table, mission).splitlines()[0],
             f"{int(table.collisions.size)} runs in {table.wall_time_s:.1f} s; table.json holds every setting, table.md the same rows."]
    return write_index_html(out, f"Table I — {mission.name}", columns, rows, [png], notes)
