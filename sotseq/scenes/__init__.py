"""Scenes shipped with sotseq: missions in the public YAML format, as package data.

Each scene is a subpackage holding a ``mission.yaml`` that a user can copy and edit.
"""
