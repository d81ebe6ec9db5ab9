"""The compiled tables' layout: record dtypes and kind codes shared by every kernel.

:mod:`sotseq.simulation.encode` fills these tables from a mission; the compiled task
functions (:mod:`sotseq.tasks.kernels`, :mod:`sotseq.tasks.compiled`, each task type's
module) read them. A new task type takes a ``TASK_*`` code here.
"""

from __future__ import annotations

import numpy as np

FRAME_ROBOT = 0
FRAME_OBJECT = 1
FRAME_FIXED = 2

TASK_JOINTS = 0
TASK_FRAME = 1
TASK_GAZE = 2
TASK_HINGE = 3

EVENT_ENTRY = 0
EVENT_REGULATED = 1
EVENT_REMOVAL = 2


#: A frame slot: kind (``FRAME_*``), index ``u`` in the frame cache (robot frames), object
#: (object frames), and the offset in the object or the fixed world placement.
FRAME_DTYPE = np.dtype(
    [
        ("kind", np.int64),
        ("u", np.int64),
        ("obj", np.int64),
        ("rot", np.float64, (3, 3)),
        ("pos", np.float64, (3,)),
    ],
    align=True,
)

#: An object: constants (root, placement in the root, initial pose, hinge) and the mutable
#: state of :class:`~sotseq.scene.model.SceneState` (held, grasp record, hinge angle and pose while
#: not held; used for roots only). The grasp frame ``g_u`` is a frame-cache index.
OBJECT_DTYPE = np.dtype(
    [
        ("root", np.int64),
        ("hinged", np.bool_),
        ("in_root_rot", np.float64, (3, 3)),
        ("in_root_pos", np.float64, (3,)),
        ("rot0", np.float64, (3, 3)),
        ("pos0", np.float64, (3,)),
        ("axis", np.float64, (3,)),
        ("point", np.float64, (3,)),
        ("held", np.bool_),
        ("g_u", np.int64),
        ("g_rot", np.float64, (3, 3)),
        ("g_pos", np.float64, (3,)),
        ("g_angle", np.float64),
        ("g_u0", np.float64, (3,)),
        ("g_rho0", np.float64),
        ("g_z0", np.float64),
        ("g_rel", np.float64, (3, 3)),
        ("angle", np.float64),
        ("pose_rot", np.float64, (3, 3)),
        ("pose_pos", np.float64, (3,)),
    ],
    align=True,
)

#: An attach/release action: fired at ``event`` of ``task`` on object ``obj`` by frame ``u``.
EVENT_DTYPE = np.dtype(
    [
        ("task", np.int64),
        ("event", np.int64),
        ("obj", np.int64),
        ("attach", np.bool_),
        ("u", np.int64),
    ],
    align=True,
)

#: A task (see the module doc); joint tasks index ``jidx/jtarget`` from ``jptr`` on.
TASK_DTYPE = np.dtype(
    [
        ("type", np.int64),
        ("dim", np.int64),
        ("tol", np.float64),
        ("frame", np.int64),
        ("ref", np.int64),
        ("row0", np.int64),
        ("rot", np.float64, (3, 3)),
        ("pos", np.float64, (3,)),
        ("jptr", np.int64),
        ("look", np.int64),
        ("basis", np.float64, (2, 3)),
        ("obj", np.int64),
        ("angle", np.float64),
    ],
    align=True,
)

#: ``g_u`` of a root object released during the tangent pass (its frozen pose moves with
#: the release: z rows of its own).
RELEASED = -2
