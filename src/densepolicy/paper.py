"""The numbers the paper reports, typed once, each with the table or figure it comes from.

Su et al., "Dense Policy: Bidirectional Autoregressive Learning of Actions", ICCV 2025. The
notebooks put ours beside these; tests/test_paper.py checks them against the paper's .tex.
A value the paper leaves out ("-" in its tables) is None.
"""

from __future__ import annotations

import numpy as np

# Table 1 ("simtask"): success (%), mean of the top-5 test points, mean ± std over seeds 0, 1, 2.
# Its header spells one column "Shelfplace"; the paper's text and figures say "Shelf Place", as we do.
SIM_BENCHMARKS = {
    "Adroit": ("Door", "Pen"),
    "DexArt": ("Laptop", "Toilet"),
    "MetaWorld": ("Bin Picking", "Box Close", "Hammer", "Peg Insert Side", "Disassemble", "Shelf Place", "Reach"),
}
SIM_TASKS = tuple(task for tasks in SIM_BENCHMARKS.values() for task in tasks)
# Our MetaWorld v3 environment names -> the paper's column names (the paper used MetaWorld v2).
METAWORLD_TASKS = {
    "bin-picking-v3": "Bin Picking",
    "box-close-v3": "Box Close",
    "hammer-v3": "Hammer",
    "peg-insert-side-v3": "Peg Insert Side",
    "disassemble-v3": "Disassemble",
    "shelf-place-v3": "Shelf Place",
    "reach-v3": "Reach",
}
# Our Adroit environment names -> the paper's columns (gymnasium-robotics' AdroitHandDoor/Pen-v1).
ADROIT_TASKS = {"adroit-door": "Door", "adroit-pen": "Pen"}
# Table 1's rows: the paper's method -> our variant, then our modality beyond the paper.
SIM_ROWS = {
    "3D Dense": "dense-pointcloud",
    "DP3": "diffusion-pointcloud",
    "2D Dense": "dense-image",
    "DP": "diffusion-image",
    "state Dense (beyond the paper)": "dense-state",
    "state DP (beyond the paper)": "diffusion-state",
}
TASK_COLUMNS = {**ADROIT_TASKS, **METAWORLD_TASKS}
AVG = "Avg"  # Table 1's last column; ours is the task "Avg" of table_sim.csv and comparison.csv

# DP3's UNet widths (its repository's configs) -> the name a row or legend gives our 3-D diffusion head
# at that width: dp3.yaml's DP3, and simple_dp3.yaml's lighter Simple DP3 (the same encoder and workspace).
DP3_DOWN_DIMS = (512, 1024, 2048)
DP3_WIDTHS = {DP3_DOWN_DIMS: "DP3", (128, 256, 384): "Simple DP3"}


def variant_name(variant: str, method: str, modality: str, down_dims: tuple[int, ...] | None) -> str:
    """The name every table and figure gives a variant: its Table 1 row, but the 3-D diffusion head named by its
    UNet's width `down_dims` (`DP3_WIDTHS`; any other width, say 64-128-256, "DP3-small (64-128-256)"), so that
    a narrower UNet is never shown as DP3; a variant outside Table 1, its own name."""
    if method == "diffusion" and modality == "pointcloud":
        size = "small" if sum(down_dims) < sum(DP3_DOWN_DIMS) else "wide"
        return DP3_WIDTHS.get(tuple(down_dims), f"DP3-{size} ({'-'.join(map(str, down_dims))})")
    return {ours: row for row, ours in SIM_ROWS.items()}.get(variant, variant)


def average(cells: list[tuple[float, float]]) -> tuple[float, float]:
    """Table 1's Avg of (mean, std) cells: the mean of the means and the mean of the stds, as the paper
    computes its own (tests/test_paper.py); NaN where there are none."""
    if not cells:
        return float("nan"), float("nan")
    means, stds = zip(*cells)
    return float(np.mean(means)), float(np.mean(stds))


def reported_average(method: str, columns: list[str]) -> tuple[float, float] | None:
    """The paper's Avg of `method` over `columns` only (the tasks that ours ran), None unless Table 1 has
    `method` on every one of them."""
    reported = TABLE_SIM.get(method, {})
    if not columns or not set(columns) <= reported.keys():
        return None
    return average([reported[column] for column in columns])


def _row(*cells: tuple[int, int]) -> dict[str, tuple[int, int]]:
    return dict(zip((*SIM_TASKS, "Avg"), cells, strict=True))


# Columns (SIM_TASKS, then the average): Door, Pen | Laptop, Toilet | Bin Picking, Box Close, Hammer,
# Peg Insert Side, Disassemble, Shelf Place, Reach | Avg.
TABLE_SIM = {
    "3D Dense": _row((72, 3), (61, 0), (85, 4), (74, 3), (47, 10), (69, 8), (100, 0), (82, 4), (98, 1), (77, 4),
                     (31, 3), (72, 4)),
    "DP3": _row((62, 4), (43, 6), (81, 2), (71, 3), (34, 30), (42, 3), (76, 4), (69, 7), (69, 4), (17, 10), (24, 1),
                (53, 7)),
    "2D Dense": _row((59, 8), (65, 1), (28, 7), (36, 8), (25, 2), (51, 3), (86, 4), (60, 7), (71, 6), (59, 6),
                     (27, 4), (52, 5)),
    "DP": _row((37, 2), (13, 2), (31, 4), (26, 8), (15, 4), (30, 5), (15, 6), (34, 7), (43, 7), (11, 3), (18, 2),
               (25, 5)),
}  # fmt: skip

# Table 2 ("realtask"): 20 real-robot trials per method and task (Flexiv Rizon arm, RealSense cameras).
TABLE_REAL_COLUMNS = (
    ("Put Bread", "Succ. (%)"),
    ("Open Drawer", "Succ. (%)"),
    ("Pour Balls", "Poured (%)"),
    ("Pour Balls", "Balls (of 10)"),
    ("Pour Balls", "Complete (%)"),
    ("Flower Arrangement", "Succ. (%)"),
    ("Flower Arrangement", "Flowers (of 3)"),
)
TABLE_REAL = {
    "3D Dense": (85, 45, 85, 7.30, 60, 70, 1.0),
    "RISE": (75, 40, 95, 6.85, 25, 50, 0.6),
    "2D Dense": (55, 20, 35, 3.30, 25, None, None),
    "Diffusion Policy": (40, 20, 30, 2.35, 20, None, None),
    "ACT": (35, 10, 30, 2.75, 20, None, None),
}

# Figure "succcomp" (learning efficiency, real robot, Pour Balls in 2D): balls poured over the
# maximum (%) at each training epoch. The .tex holds the plot only; these are its values as read
# from the published figure.
LEARNING_EFFICIENCY_EPOCHS = (200, 400, 600, 800, 1000)
LEARNING_EFFICIENCY = {
    "Dense": (0, 17.5, 27.5, 35, 67.5),
    "DP": (0, 12.5, 25, 25, 50),
    "ACT": (0, 15, 35, 15, 40),
}

# Figure "infcomp": action head alone, on already-encoded observations; hardware not stated (the
# robot workstation of section 5.1 has an RTX 2080 Ti). Read from the figure; the text confirms
# Dense - DP = 9.19M parameters and DP / Dense latency "nearly ten times".
INFERENCE = {
    "ACT": {"parameters_millions": 62.35, "latency_ms": 7.82},
    "Dense": {"parameters_millions": 28.77, "latency_ms": 9.65},
    "DP": {"parameters_millions": 19.58, "latency_ms": 95.98},
}
