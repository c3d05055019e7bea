"""Evaluation plots: files, sizes, colours per label and the per-environment scenes."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from vqbet_cli.envs.registry import make_env
from vqbet_cli.errors import NotAvailableError
from vqbet_cli.evaluate.plots import (
    DPI,
    INCOMPLETE_COLOR,
    OTHER_COLOR,
    OTHER_LABEL,
    PALETTE,
    Trajectory,
    fold_rare_outcomes,
    label_colors,
    write_eval_plots,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
PUSHT_LABELS = ["clockwise", "counter-clockwise", "no turn", None]
BLOCKPUSH_LABELS = ["b0->t0, b1->t1", "b1->t0, b0->t1", None]


def rollouts(env_name: str, labels: list[str | None], steps: int = 8) -> list[Trajectory]:
    """One short random-action episode of the real env per label."""
    env = make_env(env_name)
    episodes = []
    for seed, label in enumerate(labels):
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        rows = [obs]
        for _ in range(steps):
            obs, *_ = env.step(env.action_space.sample())
            rows.append(obs)
        episodes.append(Trajectory(np.stack(rows), label))
    return episodes


def read_png(path: Path) -> Image.Image:
    assert path.is_file()
    assert path.read_bytes()[:8] == PNG_MAGIC
    image = Image.open(path)
    image.load()
    return image


def assert_size(image: Image.Image, inches: tuple[float, float]) -> None:
    width, height = image.size
    assert abs(width - inches[0] * DPI) <= 0.05 * inches[0] * DPI
    assert abs(height - inches[1] * DPI) <= 0.05 * inches[1] * DPI


@pytest.mark.parametrize(
    ("env_name", "labels"), [("pusht", PUSHT_LABELS), ("blockpush", BLOCKPUSH_LABELS)]
)
def test_writes_all_plots_with_data(
    env_name: str, labels: list[str | None], tmp_path: Path
) -> None:
    policy = rollouts(env_name, labels)
    data = rollouts(env_name, labels[::-1])
    paths = write_eval_plots(env_name, policy, data, [0.1, 0.5, 0.9, 1.0], "coverage", tmp_path)
    assert [p.name for p in paths] == ["trajectories.png", "data_vs_policy.png", "scores.png"]
    assert all(p.parent == tmp_path for p in paths)
    single = read_png(paths[0])
    double = read_png(paths[1])
    scores = read_png(paths[2])
    assert_size(single, (4.5, 5.0))
    assert_size(double, (8.0, 4.5))
    assert 250 <= scores.size[0] <= 500 and scores.size[1] < scores.size[0]
    # No temporaries are left beside the images.
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in paths)


def test_no_comparison_without_data(tmp_path: Path) -> None:
    policy = rollouts("pusht", PUSHT_LABELS[:2])
    paths = write_eval_plots("pusht", policy, None, [0.3, 0.7], "final_coverage", tmp_path)
    assert [p.name for p in paths] == ["trajectories.png", "scores.png"]
    assert not (tmp_path / "data_vs_policy.png").exists()
    # An empty data set is the same as none.
    other = tmp_path / "empty"
    paths = write_eval_plots("pusht", policy, [], [], "final_coverage", other)
    assert not (other / "data_vs_policy.png").exists()
    for path in paths:
        read_png(path)


def test_label_colors_are_deterministic() -> None:
    colors = label_colors(["b", None, "a", "c", "a"])
    assert colors == {
        "a": PALETTE[0],
        "b": PALETTE[1],
        "c": PALETTE[2],
        OTHER_LABEL: OTHER_COLOR,
        None: INCOMPLETE_COLOR,
    }
    # Input order and repeats do not matter; only the set of labels does.
    assert label_colors(["c", "a", "b"]) == colors
    assert INCOMPLETE_COLOR not in PALETTE and OTHER_COLOR not in PALETTE
    assert len(set(PALETTE)) == len(PALETTE)
    many = label_colors([f"label {i:02d}" for i in range(len(PALETTE) + 2)])
    assert many["label 00"] == many[f"label {len(PALETTE):02d}"] == PALETTE[0]


def test_rare_outcomes_are_folded_into_one_label_counted_over_both_groups() -> None:
    obs = np.zeros((2, 20))
    # Outcome i is seen i + 1 times in the policy's episodes; "x" once there, 20 times in data.
    policy = [Trajectory(obs, f"o{i:02d}") for i in range(12) for _ in range(i + 1)]
    policy += [Trajectory(obs, "x"), Trajectory(obs, None)]
    data = [Trajectory(obs, "x") for _ in range(20)]
    folded_policy, folded_data = fold_rare_outcomes([policy, data], keep=4)
    assert [t.outcome for t in folded_data] == ["x"] * 20
    kept = {t.outcome for t in folded_policy}
    assert kept == {"x", "o11", "o10", "o09", OTHER_LABEL, None}
    assert sum(t.outcome == OTHER_LABEL for t in folded_policy) == sum(range(1, 10))
    assert all(a.obs is b.obs for a, b in zip(policy, folded_policy, strict=True))
    # Few enough outcomes are left as they are.
    assert fold_rare_outcomes([policy], keep=13) == [policy]


def test_too_many_task_orders_are_drawn_by_their_first_task() -> None:
    obs = np.zeros((2, 30))
    orders = ["a > b > c", "a > c > b", "b > a > c", "b > c > a", "c > a > b", None]
    episodes = [Trajectory(obs, o) for o in orders]
    first_two = ["a > ...", "a > ...", "b > ...", "b > ..."]
    (folded,) = fold_rare_outcomes([episodes], keep=3)
    assert [t.outcome for t in folded] == [*first_two, "c > ...", None]
    # More first tasks than colours: the rarest first tasks are folded too.
    (folded,) = fold_rare_outcomes([episodes], keep=2)
    assert [t.outcome for t in folded] == [*first_two, OTHER_LABEL, None]


def test_hundreds_of_outcomes_plot_without_layout_warnings(tmp_path: Path) -> None:
    import warnings
    from itertools import permutations

    # Kitchen-like task orders: 200 or more distinct labels made the legend squeeze the axes
    # to nothing before rare outcomes were folded.
    tasks = ["microwave", "kettle", "light switch", "slide cabinet", "hinge cabinet", "burner"]
    orders = [" > ".join(p) for p in permutations(tasks, 4)]  # 360
    rng = np.random.default_rng(0)
    policy = [Trajectory(rng.normal(size=(20, 30)), order) for order in orders]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        paths = write_eval_plots("kitchen", policy, policy, [0.5] * 360, "tasks", tmp_path)
    # Drawn by first task: six colours, nothing left over for OTHER_LABEL.
    pixels = np.asarray(read_png(paths[0]).convert("RGB"))
    assert all(_has_color(pixels, color) for color in PALETTE[:6])
    assert not _has_color(pixels, OTHER_COLOR)


def _has_color(pixels: np.ndarray, hex_color: str, tolerance: int = 12) -> bool:
    rgb = np.array([int(hex_color[i : i + 2], 16) for i in (1, 3, 5)])
    return bool(np.any(np.all(np.abs(pixels[..., :3].astype(int) - rgb) <= tolerance, axis=-1)))


def test_same_label_same_colour_in_both_panels(tmp_path: Path) -> None:
    # Data has only "b"; the policy has "a" and "b": "b" must be drawn in one colour in both.
    data = [Trajectory(t.obs, "b") for t in rollouts("pusht", [None, None])]
    policy = [Trajectory(t.obs, label) for t, label in zip(data, ["a", "b"], strict=True)]
    paths = write_eval_plots("pusht", policy, data, [1.0, 0.0], "coverage", tmp_path)
    pixels = np.asarray(read_png(paths[1]).convert("RGB"))
    scene = pixels[: int(0.8 * pixels.shape[0])]  # above the shared legend
    left, right = scene[:, : scene.shape[1] // 2], scene[:, scene.shape[1] // 2 :]
    colors = label_colors(["a", "b"])
    assert _has_color(left, colors["b"]) and _has_color(right, colors["b"])
    assert not _has_color(left, colors["a"]) and _has_color(right, colors["a"])


def test_generic_environment(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    policy = [Trajectory(rng.normal(size=(12, 5)), label) for label in ["left", "right", None]]
    paths = write_eval_plots("reacher", policy, policy[:1], [1.0, 2.0, 3.0], "return", tmp_path)
    assert len(paths) == 3
    for path in paths:
        read_png(path)
    # Scalar observations are drawn over time.
    scalar = [Trajectory(rng.normal(size=12), "only")]
    for path in write_eval_plots("counter", scalar, None, [1.0], "return", tmp_path / "1d"):
        read_png(path)


def test_scene_rejects_short_observations(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="pusht"):
        write_eval_plots("pusht", [Trajectory(np.zeros((3, 4)), None)], None, [], "s", tmp_path)


def test_missing_matplotlib(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(NotAvailableError, match="pip install matplotlib"):
        write_eval_plots("pusht", [], None, [], "coverage", tmp_path)
    assert not any(tmp_path.iterdir())
