"""Draw the figures of docs/fridge.md from the packaged fridge mission.

    .venv/bin/python docs/make_fridge_figure.py

writes ``docs/fridge-relations.png`` (the temporal relations between the tasks e0-e10,
in the manner of the paper's Fig. 2) and ``docs/fridge-scene.png`` (top and side views
of the scene with the robot's arms in their initial posture).
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import yaml
from matplotlib.patches import Circle, FancyArrowPatch, FancyBboxPatch, Polygon, Rectangle

HERE = Path(__file__).resolve().parent
MISSION = HERE.parent / "sotseq" / "scenes" / "fridge" / "mission.yaml"

RELATION_STYLE = {  # colour, label
    "begin-begin": ("#c2185b", "begin-begin: tI(a) ≤ tI(b)"),
    "regulated-begin": ("#2e7d32", "regulated-begin: tR(a) ≤ tI(b)"),
    "end-begin": ("#212121", "end-begin: tF(a) ≤ tI(b)"),
    "regulated-end": ("#1565c0", "regulated-end: tR(a) ≤ tF(b)"),
    "end-end": ("#6a1b9a", "end-end: tF(a) ≤ tF(b)"),
}
LANES = {"right arm": 2.0, "grippers": 1.0, "left arm": 0.0}


def sequential_order(tasks: list[dict], relations: list[dict]) -> list[str]:
    """Task names in an order consistent with the relations (ties: priority)."""
    prio = {t["name"]: t.get("priority", k) for k, t in enumerate(tasks)}
    indeg = {t["name"]: 0 for t in tasks}
    succ: dict[str, set[str]] = {t["name"]: set() for t in tasks}
    for r in relations:
        if r["after"] not in succ[r["before"]]:
            succ[r["before"]].add(r["after"])
            indeg[r["after"]] += 1
    ready = [n for n, d in indeg.items() if d == 0]
    order = []
    while ready:
        ready.sort(key=lambda n: prio[n])
        n = ready.pop(0)
        order.append(n)
        for s in succ[n]:
            indeg[s] -= 1
            if indeg[s] == 0:
                ready.append(s)
    return order


def draw_relations(mission: dict, out: Path) -> None:
    """The relation graph: one node per task, lanes by body part, x by sequential order."""
    tasks = mission["tasks"]
    relations = mission["relations"]
    label = {t["name"]: f"e{k}" for k, t in enumerate(tasks)}
    order = sequential_order(tasks, relations)
    pos = {
        t["name"]: (1.8 * order.index(t["name"]), LANES.get(t.get("group", ""), -1.0))
        for t in tasks
    }
    fig, ax = plt.subplots(figsize=(15, 5.2))
    w, h = 1.5, 0.52
    for t in tasks:
        x, y = pos[t["name"]]
        optional = bool(t.get("optional", False))
        ax.add_patch(
            FancyBboxPatch(
                (x - w / 2, y - h / 2),
                w,
                h,
                boxstyle="round,pad=0.02,rounding_size=0.08",
                facecolor="#dbe9f6" if optional else "#f6dcdc",
                edgecolor="#555555",
                linestyle="--" if optional else "-",
                linewidth=1.2,
                zorder=3,
            )
        )
        text = t["name"].replace("_", " ")
        ax.text(
            x,
            y + 0.09,
            label[t["name"]],
            ha="center",
            va="center",
            fontsize=11,
            fontweight="bold",
            zorder=4,
        )
        ax.text(x, y - 0.11, text, ha="center", va="center", fontsize=7.5, zorder=4)
        ax.text(
            x,
            y - h / 2 - 0.08,
            f"prio {t.get('priority')}",
            ha="center",
            va="top",
            fontsize=6.5,
            color="#666666",
        )
    seen_pairs: dict[tuple[str, str], int] = {}
    for r in relations:
        a, b = r["before"], r["after"]
        (x0, y0), (x1, y1) = pos[a], pos[b]
        k = seen_pairs.get((a, b), 0)
        seen_pairs[(a, b)] = k + 1
        color = RELATION_STYLE[r["type"]][0]
        same_lane = abs(y0 - y1) < 1e-9
        span = abs(x1 - x0)
        rad = (0.8 / span if span > 1.9 else 0.0) if same_lane else 0.12
        rad += 0.15 * k
        start = (x0 + w / 2, y0) if same_lane or x1 > x0 else (x0, y0 + np.sign(y1 - y0) * h / 2)
        end = (x1 - w / 2, y1) if same_lane or x1 > x0 else (x1, y1 - np.sign(y1 - y0) * h / 2)
        if same_lane and rad:
            start, end = (x0, y0 + h / 2), (x1, y1 + h / 2)
            rad = -rad
        ax.add_patch(
            FancyArrowPatch(
                start,
                end,
                connectionstyle=f"arc3,rad={rad}",
                arrowstyle="-|>",
                mutation_scale=13,
                color=color,
                linewidth=1.5,
                zorder=2,
                shrinkA=2,
                shrinkB=2,
            )
        )
    for lane, y in LANES.items():
        ax.text(-1.3, y, lane, ha="right", va="center", fontsize=10, style="italic")
        ax.axhline(y, color="#eeeeee", linewidth=8, zorder=0)
    handles = [
        plt.Line2D([], [], color=c, linewidth=2, label=lab)
        for c, lab in (RELATION_STYLE[t] for t in dict.fromkeys(r["type"] for r in relations))
    ]
    handles += [
        Rectangle((0, 0), 1, 1, facecolor="#f6dcdc", edgecolor="#555555", label="main task"),
        Rectangle(
            (0, 0),
            1,
            1,
            facecolor="#dbe9f6",
            edgecolor="#555555",
            linestyle="--",
            label="optional task (waypoint)",
        ),
    ]
    ax.legend(
        handles=handles,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.02),
        ncol=5,
        fontsize=8.5,
        frameon=False,
    )
    ax.set_xlim(-2.6, 1.8 * (len(tasks) - 1) + 1.0)
    ax.set_ylim(-0.75, 2.95)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title(
        f"{mission['name']}: temporal relations (x: order of the sequential baseline)",
        fontsize=12,
    )
    fig.savefig(out, dpi=130, bbox_inches="tight")
    plt.close(fig)


def _rz(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _box_corners(size: list[float], centre: np.ndarray, rot: np.ndarray) -> np.ndarray:
    half = np.asarray(size) / 2
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return centre + (signs * half) @ rot.T


def _draw_object(
    ax: plt.Axes,
    obj: dict,
    plane: tuple[int, int],
    rot: np.ndarray,
    centre: np.ndarray,
    **style: object,
) -> None:
    shape, size = next(iter(obj["shape"].items()))
    i, j = plane
    if shape == "box":
        pts = _box_corners(size, centre, rot)[:, [i, j]]
        from scipy.spatial import ConvexHull

        hull = ConvexHull(pts)
        ax.add_patch(Polygon(pts[hull.vertices], closed=True, **style))
    elif shape in ("cylinder", "capsule"):
        r, length = size
        if (i, j) == (0, 1):
            ax.add_patch(Circle((centre[i], centre[j]), r, **style))
        else:
            ax.add_patch(Rectangle((centre[i] - r, centre[j] - length / 2), 2 * r, length, **style))
    else:  # sphere
        ax.add_patch(
            Circle((centre[i], centre[j]), size if np.isscalar(size) else size[0], **style)
        )


def _cut_by(obj: dict, centre: np.ndarray, z: float) -> bool:
    """Whether the horizontal plane at height z cuts the (axis-aligned) object."""
    shape, size = next(iter(obj["shape"].items()))
    half = {
        "box": lambda: size[2] / 2,
        "cylinder": lambda: size[1] / 2,
        "capsule": lambda: size[1] / 2 + size[0],
    }.get(shape, lambda: size[0])()
    return bool(abs(z - centre[2]) <= half)


def _arm_chains() -> dict[str, np.ndarray] | None:
    """World positions of the arm joints at the mission's initial posture (needs sotseq)."""
    try:
        from sotseq.mission.model import load_mission
        from sotseq.robot.configuration import Configuration
    except ImportError:
        return None
    mission = load_mission(MISSION)
    robot = mission.robot
    conf = Configuration(robot, mission.q0)
    chains = {}
    for side in ("left", "right"):
        names = [f"arm_{side}_{k}_link" for k in range(1, 8)] + [f"gripper_{side}_base_link"]
        pts = [conf.frame_placement(robot.frame_id(n)).translation for n in names]
        fid = robot.frame_id(f"gripper_{side}_base_link")
        tip = conf.frame_placement(fid).act(np.array([0.0, 0.0, -0.12]))
        chains[side] = np.array([*pts, tip])
    return chains


def draw_scene(mission: dict, out: Path) -> None:
    """Top (x-y) and side (x-z) views: fridge, door closed and open, handle, can, arms."""
    objects = {o["name"]: o for o in mission["objects"]}
    door = objects["door"]
    hinge = door["hinge"]
    theta = next(float(t["target"]) for t in mission["tasks"] if t["type"] == "hinge")
    children = {n for n, o in objects.items() if o.get("parent") == "door"} | {"door"}
    chains = _arm_chains()
    can = np.asarray(objects["can"]["pose"]["position"], float)
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.6))
    views = (
        (axes[0], (0, 1), f"top view, section at the can's height z = {can[2]:.2f} m"),
        (axes[1], (0, 2), "side view (x forward, z up)"),
    )
    for ax, plane, title in views:
        for name, obj in objects.items():
            centre = np.asarray(obj.get("pose", {}).get("position", [0, 0, 0]), float)
            if plane == (0, 1) and not _cut_by(obj, centre, can[2]):
                continue
            color = tuple(obj.get("color", (0.7, 0.7, 0.75, 1.0)))
            style = {
                "facecolor": color[:3],
                "edgecolor": "#333333",
                "linewidth": 0.8,
                "alpha": 0.85,
            }
            _draw_object(ax, obj, plane, np.eye(3), centre, **style)
            if name in children and plane == (0, 1):
                c = np.asarray(hinge["point"], float)
                R = _rz(theta)
                _draw_object(
                    ax,
                    obj,
                    plane,
                    R,
                    c + R @ (centre - c),
                    facecolor="none",
                    edgecolor="#777777",
                    linestyle="--",
                    linewidth=1.0,
                )
        if plane == (0, 1):
            c = hinge["point"]
            ax.plot(c[0], c[1], "k^", markersize=7)
            ax.annotate(
                f"hinge (door open: {theta:.2f} rad, dashed)",
                (c[0], c[1]),
                xytext=(0.62, -0.42),
                fontsize=8,
                arrowprops={"arrowstyle": "-"},
            )
        if chains is not None:
            for side, pts in chains.items():
                ax.plot(
                    pts[:, plane[0]],
                    pts[:, plane[1]],
                    "o-",
                    color="#1f77b4" if side == "left" else "#d62728",
                    markersize=3,
                    linewidth=2,
                    label=f"{side} arm at t = 0",
                )
        ax.plot(0, 0 if plane == (0, 1) else 1.019, "ks", markersize=6)
        ax.set_title(title, fontsize=10)
        ax.set_aspect("equal")
        ax.grid(True, color="#eeeeee")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]" if plane == (0, 1) else "z [m]")
    axes[0].set_xlim(-0.15, 1.1)
    axes[0].set_ylim(-0.55, 0.6)
    axes[1].set_xlim(-0.15, 1.1)
    axes[1].set_ylim(0.0, 1.5)
    axes[0].legend(loc="upper left", fontsize=8)
    fig.suptitle(f"{mission['name']}: the scene ({MISSION.relative_to(HERE.parent)})", fontsize=11)
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)


def main() -> None:
    """Write both figures next to this script."""
    mission = yaml.safe_load(MISSION.read_text(encoding="utf-8"))
    draw_relations(mission, HERE / "fridge-relations.png")
    draw_scene(mission, HERE / "fridge-scene.png")
    print(f"wrote {HERE / 'fridge-relations.png'} and {HERE / 'fridge-scene.png'}")


if __name__ == "__main__":
    main()
