"""The world during a run, and worlds that differ from the mission's.

- :mod:`~sotseq.scene.model`: static, hinged and carried objects (:class:`Scene`,
  :class:`SceneState`);
- :mod:`~sotseq.scene.perturb`: perturbation specs and drawn worlds (:class:`World`).
"""

from sotseq.scene.model import Scene, SceneState

__all__ = ["Scene", "SceneState"]
