"""`fleetctl sweep`: the command around :mod:`fleetctl.sim.sweep` (parse, run with a progress
bar, write the folder, print the table). Bad input raises :class:`SweepInput` (exit 2)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path as FsPath

from missionfile.errors import BadInput


class SweepInput(BadInput):
    """A one-line message naming the option; the CLI exits 2."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", help="mission YAML file")
    p.add_argument("--set", action="append", default=[], metavar="KEY=V1,V2", dest="sets",
                   help="a swept mission key (dotted path into the YAML, e.g. network.dropout=0,0.3,0.5); repeatable: the cells are the grid")
    p.add_argument("--runs", type=int, default=100, help="seeded runs per cell (default 100)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder: sweep.json, sweep.md, a figure per key")
    p.add_argument("--workers", type=int, help="processes (default: every local core; 1: no pool)")
    p.add_argument("--information", choices=("auto", "full", "own"), default="auto",
                   help="full information, each boat's own view, or auto: own views when the network loses or delays anything")
    p.add_argument("--seed", type=int, help="override the mission's seed")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="run the cells' units on this Dask distributed cluster instead of the local pool (extra: distributed)")


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from missionfile import ConfigError

    # the sweep (numpy, the batch simulator) loads when one runs: every fleetctl command builds this parser
    from .sweep import grid, load_raw, parse_set, run_sweep
    from .sweep_report import write_sweep

    if args.runs < 1:
        raise SweepInput(f"--runs: must be >= 1, got {args.runs}")
    if args.workers is not None and args.workers < 1:
        raise SweepInput(f"--workers: must be >= 1, got {args.workers}")
    if not args.sets:
        raise SweepInput("--set: give at least one KEY=V1,V2,... to sweep")
    sets = []
    for s in args.sets:
        try:
            sets.append(parse_set(s))
        except ValueError as exc:
            raise SweepInput(f"--set: {exc}") from None
    raw = load_raw(args.mission)  # ConfigError (the parser's message) for a bad file
    if not isinstance(raw, dict):
        raise ConfigError(args.mission, "", "must be a mapping")
    try:
        cells = grid(raw, args.mission, sets, seed=args.seed)
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        raise SweepInput(f"--set: {exc}") from None
    total = len(cells) * args.runs
    t0 = time.perf_counter()
    with Progress(
        TextColumn("[bold]sweep[/] {task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn(),
        console=Console(stderr=True), transient=True,
        auto_refresh=False,  # no refresh thread: the pool's workers fork from a single-threaded process
    ) as bar:
        task = bar.add_task(f"{len(cells)} cells x {args.runs} runs", total=total)
        bar.refresh()
        def advance(runs: int) -> None:
            bar.advance(task, runs)
            bar.refresh()

        try:
            sw = run_sweep(cells, args.runs, information=args.information, workers=args.workers,
                           progress=advance, scheduler=args.scheduler)
        except RuntimeError as exc:  # the Dask extra missing
            raise SweepInput(f"--scheduler: {exc}") from None
        except OSError as exc:  # no scheduler there
            raise SweepInput(f"--scheduler: cannot reach {args.scheduler}: {exc}") from None
    out = FsPath(args.out)
    files = write_sweep(out, sw, mission_file=args.mission, command=" ".join(["fleetctl", "sweep", *sys.argv[2:]]))
    where = f"Dask cluster {sw.scheduler}" if sw.scheduler else f"{sw.workers} workers"
    print(f"{args.mission}: {len(cells)} cells x {args.runs} runs = {total} runs in {time.perf_counter() - t0:.1f} s ({where})")
    print(files["md"].read_text(), end="")
    print(f"report: {files['html']}, {files['json']}, {files['md']}, " + ", ".join(str(f) for f in files["figures"]))
    return 0
