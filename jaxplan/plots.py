"""Figures: 3-D tool paths among the obstacles, joint angles over the steps of a plan.

Matplotlib with the Agg backend (no display needed); every function writes PNGs and returns their paths.
"""

from __future__ import annotations

import os

import numpy as np

from .compiling import jit
from .kinematics import Arm, tool_pose
from .scene import Scene, as_primitives, atomic_write_text


@jit
def _tool_xyz(arm: Arm, q):
    """[..., n] rad -> [..., 3] m, the tool point (one compiled call for all of a figure's paths)."""
    return tool_pose(arm, q)[..., :3, 3]


def tool_points(arm: Arm, paths: list[np.ndarray]) -> list[np.ndarray]:
    """The tool point along each path ([k_i, n] rad -> [k_i, 3] m), from one FK call on the paths padded
    to the longest. Eager FK per path compiled its operations again for every new path length: the
    demo's figures of 192 synthetic orchard paths took 83 s on a 2-core CPU, 3.3 s from one call."""
    if not len(paths):
        return []
    k = max(len(q) for q in paths)
    padded = np.stack([np.concatenate([q, np.repeat(q[-1:], k - len(q), 0)]) for q in paths]).astype(np.float32)
    x = np.asarray(_tool_xyz(arm, padded))
    return [x[i, : len(q)] for i, q in enumerate(paths)]


def _save(fig, path: str) -> None:
    """Saves a figure atomically (rendered in memory, then temporary file + rename)."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, dpi=110, format=os.path.splitext(path)[1].lstrip(".") or "png")
    atomic_write_text(path, buf.getvalue())


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _surface_points(scene: Scene, per: int = 60, rng=None) -> dict[str, np.ndarray]:
    """Points on the obstacles' surfaces, for a light scatter rendering, by role colour."""
    rng = rng or np.random.default_rng(0)
    p = as_primitives(scene)
    out: dict[str, list] = {"fruit": [], "wood": [], "foliage": [], "box": []}

    def sphere_pts(c, r, k):
        u = rng.normal(size=(k, 3))
        return c + r * u / np.linalg.norm(u, axis=1, keepdims=True)

    for c, r in zip(p["sphere"]["center"], p["sphere"]["radius"]):
        out["fruit" if r < 0.06 else "foliage"].append(sphere_pts(c, r, per // 3))
    for a, b, r in zip(p["capsule"]["a"], p["capsule"]["b"], p["capsule"]["radius"]):
        t = rng.uniform(size=(per, 1))
        out["wood"].append(sphere_pts(a + t * (b - a), r, per))
    for c, R, s in zip(p["ellipsoid"]["center"], p["ellipsoid"]["rot"], p["ellipsoid"]["radii"]):
        u = rng.normal(size=(per, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        out["foliage"].append(c + (u * s) @ R.T)
    for c, R, h in zip(p["box"]["center"], p["box"]["rot"], p["box"]["half"]):
        out["box"].append(c + (rng.uniform(-1, 1, (per, 3)) * h) @ R.T)
    for c, R, r, h in zip(p["cylinder"]["center"], p["cylinder"]["rot"], p["cylinder"]["radius"], p["cylinder"]["half_length"]):
        a = rng.uniform(0, 2 * np.pi, per)
        loc = np.stack([r * np.cos(a), r * np.sin(a), rng.uniform(-h, h, per)], 1)
        out["wood"].append(c + loc @ R.T)
    return {k: np.concatenate(v) if v else np.zeros((0, 3)) for k, v in out.items()}


def paths_3d(arm: Arm, scene: Scene, paths: list[np.ndarray], path: str, title: str = "", max_paths: int = 60) -> str:
    """3-D figure of tool-point paths (one line each, start ● goal ★) among the scene's obstacles."""
    plt = _plt()
    fig = plt.figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    colours = {"fruit": "tab:red", "wood": "saddlebrown", "foliage": "forestgreen", "box": "grey"}
    for k, pts in _surface_points(scene).items():
        if len(pts):
            ax.scatter(*pts.T, s=1, c=colours[k], alpha=0.25 if k == "foliage" else 0.6, depthshade=False)
    tg = as_primitives(scene)["target"]["center"]
    if len(tg):
        ax.scatter(*tg.T, s=60, c="gold", edgecolors="k", marker="o", label="pick targets")
    cmap = plt.get_cmap("viridis")
    for i, x in enumerate(tool_points(arm, paths[:max_paths])):
        ax.plot(*x.T, lw=1.0, color=cmap(i / max(1, min(len(paths), max_paths) - 1)))
        ax.scatter(*x[0], s=8, c="k", label="tool at the start" if i == 0 else None)
        ax.scatter(*x[-1], s=25, c="tab:blue", marker="*", label="tool at the goal" if i == 0 else None)
    ax.scatter([0], [0], [0], s=80, c="k", marker="s", label="arm base")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(title or f"{min(len(paths), max_paths)} tool paths")
    ax.legend(loc="upper left")
    ax.view_init(elev=22, azim=-120)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path


def joint_angles(arm: Arm, q: np.ndarray, path: str, title: str = "joint angles over the steps of one plan") -> str:
    """Joint angles (rad) and tool x, y, z (m) against waypoint index (the paper's Fig. 15)."""
    plt = _plt()
    (x,) = tool_points(arm, [np.asarray(q)])
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    for j in range(q.shape[1]):
        a1.plot(q[:, j], label=arm.joint_names[j])
    a1.set_xlabel("waypoint")
    a1.set_ylabel("angle (rad)")
    a1.legend(fontsize=8)
    a1.set_title(title)
    for j, name in enumerate("xyz"):
        a2.plot(x[:, j], label=name)
    a2.set_xlabel("waypoint")
    a2.set_ylabel("tool position (m)")
    a2.legend()
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path


def demo_figures(arm: Arm, scene: Scene, res, out: str) -> list[str]:
    """The demo's figures: ``paths_3d.png`` (successful paths) and ``joint_angles.png`` (one plan)."""
    ok = np.where(np.asarray(res.success))[0]
    paths = [np.asarray(res.path[i][: int(res.n_waypoints[i])]) for i in ok]
    files = [paths_3d(arm, scene, paths, os.path.join(out, "paths_3d.png"), f"{len(ok)} successful picks (tool paths)")]
    if len(paths):
        longest = max(range(len(paths)), key=lambda i: len(paths[i]))
        files.append(joint_angles(arm, paths[longest], os.path.join(out, "joint_angles.png")))
    return files


def heatmap(x_values: np.ndarray, y_values: np.ndarray, Z: np.ndarray, path: str, *, xlabel: str, ylabel: str = "",
            title: str = "", fmt: str = ".3g") -> str:
    """Heat map of ``Z [Y, X]`` over two parameter axes, each cell annotated (blank where NaN).

    Args:
      x_values: [X] values of the columns; y_values: [Y] values of the rows (NaN: an unlabelled single row).
      Z: [Y, X] the metric (e.g. a sweep's success rate, :func:`jaxplan.sweep.heatmap_grid`).
      path: PNG to write. xlabel, ylabel, title: axis labels and title. fmt: cell-label format.
    """
    plt = _plt()
    Z = np.asarray(Z, float)
    fig, ax = plt.subplots(figsize=(1.2 * len(x_values) + 3, 0.8 * len(y_values) + 2.2))
    im = ax.imshow(np.ma.masked_invalid(Z), origin="lower", aspect="auto", cmap="viridis")
    ax.set_xticks(range(len(x_values)), [f"{v:.3g}" for v in x_values])
    ax.set_yticks(range(len(y_values)), ["" if np.isnan(v) else f"{v:.3g}" for v in y_values])
    lo, hi = (np.nanmin(Z), np.nanmax(Z)) if np.isfinite(Z).any() else (0.0, 1.0)
    for j in range(Z.shape[0]):
        for i in range(Z.shape[1]):
            if np.isfinite(Z[j, i]):
                bright = (Z[j, i] - lo) > 0.6 * (hi - lo)  # dark text on the light end of viridis
                ax.text(i, j, format(Z[j, i], fmt), ha="center", va="center", color="k" if bright else "w", fontsize=8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    fig.colorbar(im, ax=ax)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path


def histograms(data: dict[str, np.ndarray], path: str, title: str = "", bins: int = 30) -> str:
    """One histogram panel per entry of ``data`` ({label: values}; NaNs dropped), median marked."""
    plt = _plt()
    k = max(1, len(data))
    fig, axes = plt.subplots(1, k, figsize=(3.6 * k, 3.2), squeeze=False)
    for ax, (label, v) in zip(axes[0], data.items()):
        v = np.asarray(v, float)
        v = v[np.isfinite(v)]
        if len(v):
            ax.hist(v, bins=bins, color="tab:blue", alpha=0.8)
            ax.axvline(np.median(v), color="k", ls="--", lw=1, label=f"median {np.median(v):.3g}")
            ax.legend(fontsize=8)
        ax.set_xlabel(label)
        ax.set_ylabel("problems")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path
