"""Initial placement of the fleet: the draw lives in missionfile.start, where the emulator
(`vehicle-sim --mission M --sysid N`, which never imports fleetctl) finds it too; one draw for
`simulate`, `mission` and every emulator started by hand."""

from missionfile.start import initial_poses, start_pose

__all__ = ["initial_poses", "start_pose"]
