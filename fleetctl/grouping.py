"""The ``A ::: B`` grammar (one definition, in :mod:`vehicle_sim.grouping`, which the emulator's
command line uses too; vehicle_sim never imports fleetctl, so the grammar lives on its side)."""

from vehicle_sim.grouping import SEPARATOR, group_command, split_groups

__all__ = ["SEPARATOR", "group_command", "split_groups"]
