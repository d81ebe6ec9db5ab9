"""Schedules: entry and removal times and gains of each task, absolute or relative (12)-(13).

:mod:`~sotseq.schedule.model` holds :class:`Schedule`, the relations' orders, the relative
parameterization and the schedule.json reader and writer.
"""

from sotseq.schedule.model import Schedule, load_schedule, schedule_from_dict, schedule_to_dict

__all__ = ["Schedule", "load_schedule", "schedule_from_dict", "schedule_to_dict"]
