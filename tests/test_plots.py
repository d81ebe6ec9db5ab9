"""Tests of the schedule and error figures (Figs. 3 and 4 of the paper)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from sotseq.errors import SotseqError
from sotseq.outputs.plots import RELATION_TYPES, GanttRow, plot_errors, plot_gantt

# The fridge mission of the paper (Sec. "Experiment"), with a plausible schedule.
FRIDGE = [
    # name, tI, tR, tF, optional, group
    ("e0 open right gripper", 0.0, 1.5, 3.0, False, "grippers"),
    ("e1 right arm to fridge", 0.5, 5.0, 6.0, True, "right arm"),
    ("e2 close right gripper", 6.0, 7.0, 46.5, False, "grippers"),
    ("e3 open fridge", 7.5, 20.0, 21.0, False, "right arm"),
    ("e4 close fridge", 35.0, 45.0, 47.0, False, "right arm"),
    ("e5 open left gripper", 12.0, 13.5, 15.0, False, "grippers"),
    ("e6 left gripper in fridge area", 14.0, None, 22.0, True, "left arm"),
    ("e7 left gripper to can", 20.0, 27.0, 28.0, False, "left arm"),
    ("e8 close left gripper", 28.0, 29.5, 47.0, False, "grippers"),
    ("e9 lift can", 30.0, 32.0, 33.0, False, "left arm"),
    ("e10 remove can", 33.0, 38.0, 40.0, False, "left arm"),
]
NAMES = [r[0] for r in FRIDGE]
RELATIONS = [
    (NAMES[0], NAMES[2], "end-begin"),
    (NAMES[1], NAMES[2], "regulated-begin"),
    (NAMES[2], NAMES[3], "regulated-begin"),
    (NAMES[3], NAMES[6], "begin-begin"),
    (NAMES[5], NAMES[6], "regulated-begin"),
    (NAMES[6], NAMES[7], "end-end"),
    (NAMES[7], NAMES[8], "regulated-begin"),
    (NAMES[8], NAMES[9], "regulated-begin"),
    (NAMES[9], NAMES[10], "end-begin"),
    (NAMES[3], NAMES[4], "end-begin"),
    (NAMES[10], NAMES[4], "regulated-end"),
    (NAMES[4], NAMES[2], "regulated-end"),
    (NAMES[8], NAMES[4], "end-end"),
    (NAMES[6], NAMES[10], "regulated-end"),  # e6 is never regulated: flagged
]
GROUPS = {
    "right arm": [n for n, *_, g in FRIDGE if g == "right arm"],
    "left arm": [n for n, *_, g in FRIDGE if g == "left arm"],
    "grippers": [n for n, *_, g in FRIDGE if g == "grippers"],
}


def fridge_rows() -> list[GanttRow]:
    return [GanttRow(n, ti, tr, tf, opt, g) for n, ti, tr, tf, opt, g in FRIDGE]


def fridge_errors(
    dt: float = 0.05,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[float]]:
    """Exponentially decaying error norms, active over [tI, tF], with seeded noise."""
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 47.0 + dt / 2, dt)
    n = len(FRIDGE)
    errors = np.zeros((t.size, n))
    active = np.zeros((t.size, n), dtype=bool)
    tolerances = []
    for i, (_, ti, tr, tf, _opt, _g) in enumerate(FRIDGE):
        tol = 10.0 ** -rng.integers(2, 4)
        e0 = rng.uniform(0.2, 1.5)
        # decay rate such that ‖e(tR)‖ = tol (or slower for the unregulated task)
        rate = np.log(e0 / tol) / ((tr if tr is not None else 2 * tf) - ti)
        decay = e0 * np.exp(-rate * np.clip(t - ti, 0.0, None))
        errors[:, i] = np.maximum(decay, 0.05 * tol)  # sensor noise floor
        errors[:, i] *= 1.0 + 0.02 * rng.standard_normal(t.size)
        active[:, i] = (t >= ti) & (t <= tf)
        tolerances.append(float(tol))
    return t, errors, active, tolerances


def assert_png_not_blank(path: Path) -> None:
    assert path.is_file()
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300
    rgb = img[..., :3]
    assert float(rgb.std()) > 0.05
    colours = np.unique((rgb.reshape(-1, 3) * 255).astype(np.uint8), axis=0)
    assert len(colours) > 20


def test_gantt_draws_every_row_kind_and_relation_type(tmp_path: Path) -> None:
    """An 11-task chart with optional, unregulated tasks and all relation types renders."""
    assert {k for *_, k in RELATIONS} == set(RELATION_TYPES)
    rows = fridge_rows()
    assert any(r.regulation is None for r in rows) and any(r.optional for r in rows)
    out = plot_gantt(tmp_path / "sub" / "gantt.png", rows, RELATIONS, title="fridge", duration=47.0)
    assert out == tmp_path / "sub" / "gantt.png"
    assert_png_not_blank(out)
    # the main-task red, the optional dark blue and the cyan are all present
    rgb = (mpimg.imread(out)[..., :3] * 255).astype(int).reshape(-1, 3)
    for hex_colour in ("#b22222", "#1f3f8f", "#7fd6ef", "#f5d547"):
        target = np.array([int(hex_colour[k : k + 2], 16) for k in (1, 3, 5)])
        assert np.any(np.all(np.abs(rgb - target) <= 2, axis=1)), hex_colour
    assert not list(out.parent.glob(".gantt.png.*")), "temporary file left behind"


def test_gantt_height_scales_with_rows(tmp_path: Path) -> None:
    """More rows give a taller image, so 11+ task names stay readable."""
    few = plot_gantt(tmp_path / "few.png", fridge_rows()[:3])
    many = plot_gantt(
        tmp_path / "many.png",
        fridge_rows() + [GanttRow(f"extra {k}", k, k + 0.5, k + 1.0) for k in range(6)],
    )
    assert mpimg.imread(many).shape[0] > mpimg.imread(few).shape[0] * 1.5


def test_gantt_accepts_violated_relations_and_self_relations(tmp_path: Path) -> None:
    rows = fridge_rows()
    rels = [
        (NAMES[4], NAMES[3], "end_begin"),  # violated: e4 ends after e3 begins
        (NAMES[3], NAMES[3], "REGULATED-END"),  # tR ≤ tF of the same task
    ]
    assert_png_not_blank(plot_gantt(tmp_path / "v.png", rows, rels))


def test_gantt_svg_follows_suffix(tmp_path: Path) -> None:
    out = plot_gantt(tmp_path / "g.svg", fridge_rows(), RELATIONS[:3])
    assert out.read_text(encoding="utf-8").lstrip().startswith("<?xml")


def test_errors_figure_with_three_groups(tmp_path: Path) -> None:
    """Fig. 4: right arm, left arm and grippers panels, linear and log scales."""
    t, errors, active, tolerances = fridge_errors()
    for log in (False, True):
        out = plot_errors(
            tmp_path / f"errors-{log}.png",
            t,
            errors,
            active,
            NAMES,
            tolerances,
            GROUPS,
            title="fridge",
            log=log,
            dpi=80,
        )
        assert_png_not_blank(out)
    single = plot_errors(tmp_path / "one.png", t, errors, active, NAMES, tolerances, dpi=80)
    assert mpimg.imread(single).shape[0] < mpimg.imread(out).shape[0]


def test_errors_log_scale_tolerates_zero_errors(tmp_path: Path) -> None:
    t = np.linspace(0.0, 1.0, 11)
    errors = np.column_stack([np.linspace(1.0, 0.0, 11), np.zeros(11)])
    active = np.ones((11, 2), dtype=bool)
    out = plot_errors(tmp_path / "z.png", t, errors, active, ["a", "b"], [0.1, 0.0], log=True)
    assert_png_not_blank(out)


def test_errors_tasks_outside_groups_get_other_panel(tmp_path: Path) -> None:
    t, errors, active, tolerances = fridge_errors(dt=0.5)
    grouped = plot_errors(
        tmp_path / "g.png", t, errors, active, NAMES, tolerances, {"right arm": GROUPS["right arm"]}
    )
    full = plot_errors(
        tmp_path / "f.png", t, errors, active, NAMES, tolerances, {"right arm": NAMES}
    )
    assert mpimg.imread(grouped).shape[0] > mpimg.imread(full).shape[0]


def test_gantt_bad_inputs_name_the_problem(tmp_path: Path) -> None:
    rows = fridge_rows()
    with pytest.raises(SotseqError, match=r"unknown task 'nope'; valid: e0 open right"):
        plot_gantt(tmp_path / "x.png", rows, [(NAMES[0], "nope", "end-begin")])
    with pytest.raises(SotseqError, match=r"unknown relation type 'after'; valid: begin-begin"):
        plot_gantt(tmp_path / "x.png", rows, [(NAMES[0], NAMES[1], "after")])
    with pytest.raises(SotseqError, match="duplicate task name"):
        plot_gantt(tmp_path / "x.png", rows + rows[:1])
    with pytest.raises(SotseqError, match="at least one"):
        plot_gantt(tmp_path / "x.png", [])
    with pytest.raises(SotseqError, match="duration"):
        plot_gantt(tmp_path / "x.png", rows, duration=float("nan"))
    with pytest.raises(SotseqError, match="lower_bound must be a finite time"):
        plot_gantt(tmp_path / "x.png", rows, lower_bound=float("inf"))
    with pytest.raises(SotseqError, match="must be \\(before, after, type\\)"):
        plot_gantt(tmp_path / "x.png", rows, [(NAMES[0], NAMES[1])])  # type: ignore[list-item]
    assert not (tmp_path / "x.png").exists()


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (("a", 2.0, 1.5, 1.0), "removal time tF=1 s is before entry"),
        (("a", 0.0, 3.0, 2.0), "regulation time tR=3 s is outside"),
        (("a", 0.0, None, float("inf")), "removal time must be a finite"),
        (("", 0.0, None, 1.0), "non-empty string"),
    ],
)
def test_gantt_row_validates_times(args: tuple, match: str) -> None:
    with pytest.raises(SotseqError, match=match):
        GanttRow(*args)


def test_errors_bad_inputs_name_the_problem(tmp_path: Path) -> None:
    t, errors, active, tolerances = fridge_errors(dt=1.0)
    p = tmp_path / "x.png"
    with pytest.raises(SotseqError, match=r"= \(48, 11\), got \(48, 10\)"):
        plot_errors(p, t, errors[:, :10], active, NAMES, tolerances)
    with pytest.raises(SotseqError, match="active must have shape"):
        plot_errors(p, t, errors, active[:-1], NAMES, tolerances)
    with pytest.raises(SotseqError, match="tolerances must have one value per task"):
        plot_errors(p, t, errors, active, NAMES, tolerances[:-1])
    with pytest.raises(SotseqError, match=r"group 'arm': unknown task 'e99'; valid: e0 open"):
        plot_errors(p, t, errors, active, NAMES, tolerances, {"arm": ["e99"]})
    with pytest.raises(SotseqError, match="group 'arm' lists no task"):
        plot_errors(p, t, errors, active, NAMES, tolerances, {"arm": []})
    with pytest.raises(SotseqError, match="non-decreasing"):
        plot_errors(p, t[::-1], errors, active, NAMES, tolerances)
    with pytest.raises(SotseqError, match="duplicate task names"):
        plot_errors(p, t, errors, active, NAMES[:-1] + NAMES[:1], tolerances)
    with pytest.raises(SotseqError, match="non-negative; negative for: e0 open right gripper"):
        plot_errors(p, t, -errors, active, NAMES, tolerances)
    with pytest.raises(SotseqError, match="active must be boolean"):
        plot_errors(p, t, errors, active * 2.5, NAMES, tolerances)
    assert not p.exists()


def test_plots_never_touch_pyplot(tmp_path: Path) -> None:
    """Figures are built on the Agg canvas directly; pyplot's global state is never used."""
    code = (
        "import sys; from pathlib import Path; "
        "from sotseq.outputs.plots import GanttRow, plot_gantt, plot_errors; "
        f"d = Path({str(tmp_path)!r}); "
        "plot_gantt(d / 'g.png', [GanttRow('a', 0.0, 1.0, 2.0)]); "
        "plot_errors(d / 'e.png', [0.0, 1.0], [[1.0], [0.1]], [[True], [True]], ['a'], [0.2]); "
        "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
    assert (tmp_path / "g.png").is_file() and (tmp_path / "e.png").is_file()
