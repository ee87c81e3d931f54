"""A table's figures: Figure 4's behaviours, found in the tables' own episodes and rendered, and
Table 2 as a curve over MADDPG's env steps."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from matsm.experiments.two_robot.config import PAPER, PAPER_STEPS

FIGURE4 = {  # panel -> (table, group, row, what the episode shows)
    "together": ("table2", None, "mi", "both of our arms touch the cube at once, and it falls"),
    "in_turn": ("table2", None, "mi", "each of our arms touches the cube, never both at once, and it falls"),
    "alone": ("table2", None, "mi",
              "one of our arms pushes the cube off, the other never touches it (not the paper's)"),
    "out_of_reach": ("table3", "push", "maddpg", "neither arm touches the cube, which stays on"),
    "push_back": ("table3", "keep", "comp", "our keeper touches the cube while the pusher does, and it stays on"),
}


def touches(model, qpos) -> np.ndarray:
    """Whether any geom of each arm (links or hand) touches the cube, at each step.

    Args:
        model: the scene's MuJoCo model (``two_robot.build_model``'s).
        qpos: the scene's positions at each step, [T, nq].

    Returns:
        A bool array [T, 2]: the left arm's, then the right's.
    """
    import mujoco

    data, cube = mujoco.MjData(model), model.geom("object").id
    arm = {model.geom(f"{a}_{part}").id: i
           for i, a in enumerate(("left", "right")) for part in ("upper", "lower", "hand")}
    out = np.zeros((len(qpos), 2), bool)
    for t, q in enumerate(np.asarray(qpos)):
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        for c in data.contact[:data.ncon]:
            other = c.geom2 if c.geom1 == cube else c.geom1 if c.geom2 == cube else None
            if other in arm:
                out[t, arm[other]] = True
    return out


def shows(panel: str, touching, fell: bool) -> bool:
    """Whether an episode shows a panel of Figure 4 (``FIGURE4``'s description of it).

    Args:
        panel: one of ``FIGURE4``'s panels.
        touching: ``touches``'s [T, 2] of the episode.
        fell: whether the cube fell.

    Returns:
        True where the episode's touches and fall are the panel's.
    """
    both, each = (touching[:, 0] & touching[:, 1]).any(), touching.any(0)
    if panel == "together":
        return fell and both
    if panel == "in_turn":
        return fell and each.all() and not both
    if panel == "alone":
        return fell and each.sum() == 1
    if panel == "out_of_reach":
        return not fell and not each.any()
    return not fell and both  # push_back


def figure4(result: dict, episodes: dict, out: str | Path, panels=None) -> list[Path]:
    """Each panel of Figure 4 that this table's episodes show: the first episode that shows
    it, rendered (MP4, GIF and a PNG strip: ``figure4_PANEL``). A panel no episode shows is
    listed in ``result["figure4"]`` as None.

    Args:
        result: the table's result (``run``'s); its ``figure4`` is set here, {panel: "GROUP/ROW/E" or None}.
        episodes: the table's episodes (``run``'s), {"GROUP/ROW/E": {"qpos": [T + 1, nq], ...}}.
        out: the folder the files go to.
        panels: the panels to look for; None: all of the table's.

    Returns:
        The files written, three per panel found.
    """
    from matsm.envs import config_of
    from matsm.envs.render import frames, write_strip, write_video
    from matsm.envs.two_robot import build_model

    found: dict[str, tuple | None] = {}
    paths: list[Path] = []
    for panel, (table, group, row, _) in FIGURE4.items():
        if table != result["table"] or (panels is not None and panel not in panels):
            continue
        scene = build_model(config_of("two_robot_coop" if table == "table2" else "two_robot_push_keep"))
        found[panel] = None
        for key, ep in episodes.items():
            g, r, e = key.split("/")
            if r == row and (group is None or g == group) and shows(panel, touches(scene, ep["qpos"]),
                                                                    result["groups"][g][r]["fell"][int(e)]):
                images = frames(scene, ep["qpos"], camera="top")
                paths += [*write_video(images, Path(out) / f"figure4_{panel}"),
                          write_strip(images, Path(out) / f"figure4_{panel}")]
                found[panel] = key
                break
    result["figure4"] = found
    return paths


def curve(result: dict, out: str | Path) -> Path:
    """Table 2 as the sample-efficiency claim: each row's mean return (95% interval) against
    MADDPG's env steps at each budget, and ours minus MADDPG, paired, beneath.

    Args:
        result: a scored Table 2 (``scored``'s), with ``env_steps``.
        out: the folder the figure goes to.

    Returns:
        The figure's path, ``OUT/table2_curve.png``.
    """
    from matsm.plot import plt, save_figure

    steps = result["env_steps"]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(6.4, 6.0), sharex=True, height_ratios=(2, 1))
    for row, color in (("maddpg", "C1"), ("mi", "C0")):
        pts = [(steps[g], rows[row]["stats"]) for g, rows in result["groups"].items() if row in rows]
        x, m, lo, hi = (np.array(v) for v in zip(*((x, s.mean, *s.mean_ci) for x, s in pts)))
        top.errorbar(x, m, [m - lo, hi - m], fmt="o-", ms=3, capsize=3, color=color,
                     label={"maddpg": "MADDPG", "mi": "ours (MPC on the mutual-information model)"}[row])
    papers = [g for g, n in PAPER_STEPS.items() if steps.get(g) == n]  # budgets that are the paper's
    for g in papers:
        for row, color in (("maddpg", "C1"), ("mi", "C0")):
            top.plot(PAPER_STEPS[g], PAPER["table2"][g][row][0], "x", color=color, ms=7)
    if "ceiling" in result:  # the same episodes in every group
        c = next(iter(result["groups"].values()))["ceiling"]["stats"]
        top.axhline(c.mean, color="C2", ls="--", lw=1,
                    label=f"ceiling: MADDPG at {result['ceiling']['env_steps']:,} steps")
        top.axhspan(*c.mean_ci, color="C2", alpha=0.15, lw=0)
    top.set_ylabel(f"return of agent 0 ({result['config']['episodes']} episodes)")
    top.legend(fontsize=8, title="x: the paper's" if papers else None, title_fontsize=8)
    vs = [(steps[g], rows["mi"]["stats"].vs) for g, rows in result["groups"].items()
          if "mi" in rows and rows["mi"]["stats"].vs is not None]
    if vs:
        x, d, lo, hi = (np.array(v) for v in zip(*((x, v.diff, *v.diff_ci) for x, v in vs)))
        bottom.errorbar(x, d, [d - lo, hi - d], fmt="o-", ms=3, capsize=3, color="C0")
    bottom.axhline(0.0, color="black", lw=0.8)
    if max(steps.values()) > 10 * min(steps.values()):
        bottom.set_xscale("log")
    bottom.set_ylabel("ours minus MADDPG\n(paired, 95% CI)")
    bottom.set_xlabel("MADDPG's env steps (ours: its replay data up to there)")
    return save_figure(fig, Path(out) / "table2_curve.png")
