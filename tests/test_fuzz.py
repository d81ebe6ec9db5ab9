"""Property-based tests (hypothesis): generated and mutated missions, schedules and options.

Every outcome is exit 0 or 2 (3 needs an optimization), one ``sotseq: error:`` line per
problem on error, never a traceback or a hang, and nothing non-finite accepted. The
normal run tries a few examples per property (``SOTSEQ_FUZZ_EXAMPLES``, default 25);
``make fuzz`` tries many more. Validation only: nothing here simulates.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import os
import signal
import tempfile
from collections.abc import Iterator
from dataclasses import fields, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
import yaml
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from sotseq import limits
from sotseq._io import staged_folder
from sotseq.cli.main import get_argument_parser, main
from sotseq.errors import ScheduleError
from sotseq.mission.model import load_mission, mission_from_dict
from sotseq.schedule.model import load_schedule, mission_schedule, schedule_to_dict

EXAMPLES = int(os.environ.get("SOTSEQ_FUZZ_EXAMPLES", "25"))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    derandomize=os.environ.get("SOTSEQ_FUZZ_SEED") is None,
)
HANG = 60  # [s] an example that takes longer counts as a hang


@contextlib.contextmanager
def no_hang() -> Iterator[None]:
    def fire(*_: object) -> None:
        raise TimeoutError(f"hang: more than {HANG} s")

    old = signal.signal(signal.SIGALRM, fire)
    signal.alarm(HANG)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def run_cli(argv: list[str]) -> tuple[int, list[str]]:
    """main() in process; any exception it lets out fails the property."""
    err = io.StringIO()
    with no_hang(), contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse
            code = int(exc.code or 0)
    return code, err.getvalue().strip().splitlines()


def assert_clean_error(code: int, lines: list[str]) -> None:
    assert code in (0, 2), code
    if code == 2:
        assert lines and all(line.startswith(("sotseq", "sotseq ")) for line in lines), lines
        assert all(": error: " in line for line in lines), lines
    assert not any("Traceback" in line for line in lines)


def non_finite(obj: Any, depth: int = 0) -> list[str]:
    """Paths of the non-finite numbers held by an accepted mission."""
    if depth > 12:
        return []
    if isinstance(obj, float | np.floating):
        return [] if math.isfinite(obj) else [repr(obj)]
    if isinstance(obj, np.ndarray) and obj.dtype.kind in "fc":
        return [] if np.all(np.isfinite(obj)) else ["array"]
    if isinstance(obj, pin.SE3):
        return non_finite(obj.homogeneous, depth + 1)
    if is_dataclass(obj) and not isinstance(obj, type):
        names = [f.name for f in fields(obj) if f.name not in ("robot",)]
        return [p for n in names for p in non_finite(getattr(obj, n), depth + 1)]
    if isinstance(obj, dict | type({}.items())):
        items = obj.values() if isinstance(obj, dict) else obj
        return [p for v in items for p in non_finite(v, depth + 1)]
    if isinstance(obj, list | tuple):
        return [p for v in obj for p in non_finite(v, depth + 1)]
    return []


# -- values a malformed file holds -------------------------------------------------------

NASTY_SCALARS = st.one_of(
    st.sampled_from(
        [
            float("nan"),
            float("inf"),
            -float("inf"),
            10**400,
            -(10**30),
            1e308,
            1e-320,
            0,
            -1,
            0.0,
            True,
            None,
            "",
            "x",
            "a.b",
            "end",
            "tool0",
            "elbow_joint",
            "box",
            "a.entry",
        ]
    ),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.text(max_size=8),
)
NASTY = st.recursive(
    NASTY_SCALARS,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=3)
    ),
    max_leaves=8,
)


def paths(obj: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path to a value of a nested dict/list."""
    out = [prefix]
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += paths(v, (*prefix, i))
    return out


def mutate(data: Any, path: tuple, value: Any, action: str) -> Any:
    """Replace (or delete, or add a sibling of) the value at ``path``."""
    if not path:
        return value
    parent = data
    for key in path[:-1]:
        parent = parent[key]
    key = path[-1]
    if action == "delete":
        del parent[key]
    elif action == "add" and isinstance(parent, list):
        parent.append(value)
    elif action == "add" and isinstance(parent, dict):
        parent[f"extra_{len(parent)}"] = value
    else:
        parent[key] = value
    return data


@st.composite
def mutated(draw: st.DrawFn, base: dict) -> Any:
    data = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):
        options = paths(data)
        path = draw(st.sampled_from(options))
        action = draw(st.sampled_from(["replace", "replace", "delete", "add"]))
        if action == "delete" and not path:
            action = "replace"
        data = mutate(data, path, draw(NASTY), action)
    return data


def validate_text(text: bytes) -> tuple[int, list[str], Path]:
    folder = Path(tempfile.mkdtemp(prefix="sotseq-fuzz-"))
    path = folder / "m.yaml"
    path.write_bytes(text)
    code, lines = run_cli(["validate", str(path)])
    return code, lines, path


def check_mission_outcome(text: bytes) -> None:
    code, lines, path = validate_text(text)
    event(f"exit {code}")
    assert_clean_error(code, lines)
    if code == 0:
        assert not non_finite(load_mission(path)), "a non-finite number was accepted"


@pytest.fixture()
def scene(ur5_scene_mission) -> dict:
    return ur5_scene_mission


@FUZZ
@given(data=st.data())
def test_mutated_missions_exit_0_or_2_with_one_line_per_problem(scene, data):
    mission = data.draw(mutated(scene))
    check_mission_outcome(yaml.safe_dump(mission, allow_unicode=True).encode())


@FUZZ
@given(data=st.data())
def test_byte_mutations_of_a_mission_file_exit_0_or_2(scene, data):
    text = bytearray(yaml.safe_dump(scene).encode())
    for _ in range(data.draw(st.integers(1, 4))):
        at = data.draw(st.integers(0, len(text)))
        chunk = data.draw(
            st.one_of(
                st.binary(max_size=4),
                st.sampled_from([b"&a ", b"*a", b"[", b"{", b": ", b"\n  - ", b".nan", b"1e999"]),
            )
        )
        cut = data.draw(st.integers(0, 3))
        text[at : at + cut] = chunk
    check_mission_outcome(bytes(text))


GENERATED = st.fixed_dictionaries(
    {},
    optional={
        "name": NASTY_SCALARS,
        "robot": st.one_of(
            NASTY,
            st.fixed_dictionaries(
                {"model": st.sampled_from(["ur5", "nope"])},
                optional={"initial": NASTY, "locked_joints": NASTY, "base": NASTY},
            ),
        ),
        "dt": NASTY_SCALARS,
        "end": NASTY_SCALARS,
        "tasks": st.lists(
            st.fixed_dictionaries(
                {
                    "name": st.sampled_from(["a", "b", "c"]),
                    "type": st.sampled_from(
                        [
                            "joints",
                            "posture",
                            "position",
                            "orientation",
                            "pose",
                            "relative",
                            "gaze",
                            "hinge",
                            "nope",
                        ]
                    ),
                },
                optional={
                    k: NASTY
                    for k in (
                        "frame",
                        "target",
                        "joints",
                        "axis",
                        "reference",
                        "object",
                        "gain",
                        "schedule",
                        "tolerance",
                        "priority",
                        "fixed",
                        "optional",
                    )
                },
            ),
            max_size=3,
        ),
        "objects": NASTY,
        "relations": NASTY,
        "constraints": NASTY,
    },
)


@FUZZ
@given(mission=GENERATED)
def test_generated_missions_exit_0_or_2_with_one_line_per_problem(mission):
    check_mission_outcome(yaml.safe_dump(mission, allow_unicode=True).encode())


# -- schedule files ----------------------------------------------------------------------


@pytest.fixture()
def scheduled(scene):
    mission = mission_from_dict(scene)
    return mission, schedule_to_dict(mission, mission_schedule(mission))


@FUZZ
@given(data=st.data())
def test_mutated_schedule_files_load_finite_or_raise_one_schedule_error(scheduled, data):
    mission, good = scheduled
    sched = data.draw(mutated(good))
    text = json.dumps(sched, allow_nan=True).encode()
    if data.draw(st.booleans()):
        text = text.decode().encode(data.draw(st.sampled_from(["utf-16", "latin-1", "utf-8"])))
    path = Path(tempfile.mkdtemp(prefix="sotseq-fuzz-")) / "s.json"
    path.write_bytes(text)
    with no_hang():
        try:
            s = load_schedule(mission, path)
        except ScheduleError as exc:
            event("refused")
            assert "\n" not in str(exc)
            return
    event("accepted")
    for a in (s.entry, s.removal, s.lambda_i, s.lambda_f, s.beta):
        assert np.all(np.isfinite(a))
    assert math.isfinite(s.end) and s.duration / mission.dt <= limits.MAX_POINTS


# -- command-line options ----------------------------------------------------------------

OPTION_VALUES = st.one_of(
    st.sampled_from(["nan", "inf", "-inf", "1e-300", "1e400", "0", "-1", "", " ", "x", "3"]),
    st.text(max_size=6).filter(lambda s: not s.startswith("-")),
    st.floats(allow_nan=True).map(repr),
    st.integers(-5, 10**6).map(str),
)
OPTIONS = [
    "--dt",
    "--out",
    "--workers",
    "--margin",
    "--max-iter",
    "--starts",
    "--method",
    "--timing",
    "--simulator",
    "--gradient",
    "--fd-scheme",
    "--schedule",
    "--from",
]


@FUZZ
@given(
    command=st.sampled_from(["simulate", "baseline", "optimize", "demo", "validate", "nope"]),
    pairs=st.lists(st.tuples(st.sampled_from(OPTIONS), OPTION_VALUES), max_size=4),
)
def test_generated_options_are_refused_in_one_line_or_parsed_finite(command, pairs):
    argv = [command] + (["m.yaml"] if command != "demo" else [])
    for option, value in pairs:
        argv += [option, value]
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            args = get_argument_parser().parse_args(argv)
        except SystemExit as exc:
            event("refused")
            lines = err.getvalue().strip().splitlines()
            assert exc.code == 2 and len(lines) == 1 and ": error: " in lines[0], lines
            return
    event("accepted")
    if getattr(args, "dt", None) is not None:
        assert math.isfinite(args.dt) and args.dt > 0
    if getattr(args, "margin", None) is not None:
        assert math.isfinite(args.margin) and 0 <= args.margin < 1
    for name in ("workers", "max_iter", "starts"):
        if getattr(args, name, None) is not None:
            assert getattr(args, name) >= 1
    if getattr(args, "out", None) is not None:
        assert str(args.out).strip() not in ("", ".")


# -- run folders -------------------------------------------------------------------------


@FUZZ
@given(
    old=st.lists(st.sampled_from(["a.json", "b.png", "c.npz"]), unique=True),
    new=st.lists(st.sampled_from(["a.json", "b.png", "c.npz", "d.json"]), min_size=1, unique=True),
    fail_at=st.one_of(st.none(), st.integers(0, 3)),
    sub=st.booleans(),
)
def test_a_run_folder_is_the_old_set_or_the_whole_new_one(old, new, fail_at, sub):
    root = Path(tempfile.mkdtemp(prefix="sotseq-fuzz-"))
    out = root / "run"
    out.mkdir()
    for name in old:
        (out / name).write_text("old")
    if sub:
        (out / "baseline").mkdir()
        (out / "baseline" / "x").write_text("old")
    try:
        with staged_folder(out) as stage:
            for k, name in enumerate(new):
                if k == fail_at:
                    raise OSError("disk full")
                (stage / name).write_text("new")
            if sub:
                (stage / "baseline").mkdir()
                (stage / "baseline" / "x").write_text("new")
    except OSError:
        assert fail_at is not None and fail_at < len(new)
        assert {p.name for p in out.iterdir()} == set(old) | ({"baseline"} if sub else set())
        assert all((out / n).read_text() == "old" for n in old)
    else:
        assert all((out / n).read_text() == "new" for n in new)
        if sub:
            assert (out / "baseline" / "x").read_text() == "new"
    assert sorted(p.name for p in root.iterdir()) == ["run"]  # no staging folder left
