"""The true world of a run that the robot made towards sensed objects.

With sensing noise (``OBJ.noise=R``, :mod:`sotseq.scene.perturb`) the controller runs in
the sensed world: its tasks target the sensed objects, and a held object moves as the
sensed model says. The outcome of an execution is judged in the true world, rebuilt here
from the robot's own motion q(t):

- a free or fixed object is a rigid body: true(t) = sensed(t) · sensed(0)⁻¹ · true(0),
  held or not (the hand carries the true object with the same offset);
- a hinged object (and what is fixed to it) turns about its *true* hinge: the true scene
  is replayed along q(t), the hand grasping the true handle at the same instant as in the
  run (its q on the Euler step, :meth:`~sotseq.simulation.result.SimulationResult.q_at`)
  and releasing it at the same instant. The door
  angle is then the hand's angle about the true axis, and the grasp gap is the hand's
  distance to the true door's circle, which a wrongly sensed hinge point opens up as the
  door turns.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from sotseq.mission.model import Mission
from sotseq.robot.configuration import Configuration
from sotseq.scene.model import Scene
from sotseq.scene.perturb import World, fixed_to
from sotseq.simulation.result import SimulationResult

__all__ = ["true_result"]


def true_result(result: SimulationResult, mission: Mission, world: World) -> SimulationResult:
    """The run with the true object poses, hinge angles and grasp gaps.

    Args:
        result: The run, made in the sensed world.
        mission: The true world (:func:`~sotseq.scene.perturb.apply_world` without
            ``sensed``).
        world: The world's differences (its ``sensed`` errors).
    """
    if not world.sensed:
        return result
    scene = Scene(mission)
    owner = fixed_to(mission, list(world.sensed))
    poses = result.object_poses.copy()
    for k, obj in enumerate(mission.objects):
        root = owner.get(obj.name)
        if root is None or scene.root[obj.name] in scene.hinged:
            continue
        # true(t) = sensed(t) · sensed(0)⁻¹ · true(0): held or not, the same rigid offset
        R0 = obj.pose.rotation
        local = -R0.T @ np.asarray(world.sensed[root], dtype=float)
        poses[:, k, :3, 3] += np.einsum("nab,b->na", poses[:, k, :3, :3], local)
    hinged = sorted({scene.root[name] for name in owner} & set(scene.hinged))
    angles, gaps = result.hinge_angles.copy(), result.grasp_gap.copy()
    if hinged:
        _replay_hinged(scene, result, hinged, poses, angles, gaps)
    return replace(result, object_poses=poses, hinge_angles=angles, grasp_gap=gaps)


def _replay_hinged(
    scene: Scene,
    result: SimulationResult,
    roots: list[str],
    poses: np.ndarray,
    angles: np.ndarray,
    gaps: np.ndarray,
) -> None:
    """The true scene of hinged ``roots`` along q(t), into poses, angles and gaps."""
    mission = scene.mission
    robot = mission.robot
    state = scene.new_state()
    conf = Configuration(robot, result.q[0])
    probe = Configuration(robot, result.q[0])
    events = []  # (time, order, root, attach?)
    for root in roots:
        obj = mission.object(root)
        if obj.attach is None:
            continue
        for order, (end, attach) in enumerate(((obj.attach.start, True), (obj.attach.end, False))):
            if end is not None:
                te = result.event_time(mission.task_index(end[0]), end[1])
                if np.isfinite(te):
                    events.append((te, order, root, attach))
    events.sort()
    members = {
        root: [k for k, o in enumerate(mission.objects) if scene.root[o.name] == root]
        for root in roots
    }
    columns = {root: scene.hinged.index(root) for root in roots}
    t = result.t
    for n in range(t.size):
        while events and events[0][0] <= t[n]:
            te, _, root, attach = events.pop(0)
            probe.update(result.q_at(te))
            if attach:
                state.attach(root, probe)
            else:
                state.release(root, probe)
        conf.update(result.q[n])
        for root in roots:
            for k in members[root]:
                poses[n, k] = state.object_pose(mission.objects[k].name, conf).homogeneous
            angles[n, columns[root]] = state.hinge_angle(root, conf)
            gaps[n, columns[root]] = state.grasp_gap(root, conf)
