"""Missions: tasks, temporal relations, world objects and constraints, read from YAML.

:mod:`~sotseq.mission.model` holds the immutable description (:class:`Mission`) and its
validating reader (:func:`load_mission`, :func:`mission_from_dict`).
"""

from sotseq.mission.model import (
    Mission,
    ObjectSpec,
    Relation,
    TaskSpec,
    load_mission,
    mission_from_dict,
)

__all__ = ["Mission", "ObjectSpec", "Relation", "TaskSpec", "load_mission", "mission_from_dict"]
