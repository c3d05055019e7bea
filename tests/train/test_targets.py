from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from tests.models.tiny import tiny_vqbet
from tests.train.conftest import make_store
from vqbet_cli.data.demonstrations import load_demonstrations, policy_indices, step_windows
from vqbet_cli.models.baselines.bc import BCConfig
from vqbet_cli.models.methods import get_method
from vqbet_cli.train.stages import fit_data
from vqbet_cli.train.targets import _distinct_rows, fixed_target_tables


def _indices(tmp_path: Path, obs_window: int = 3, chunk: int = 2):
    demos = load_demonstrations(make_store(tmp_path / "d.zarr", obs_dim=6))
    episodes = np.arange(demos.n_episodes)
    windows = step_windows(demos.episode_ends, episodes)
    _, act_idx = policy_indices(demos.episode_ends, windows, obs_window, chunk)
    return demos, act_idx


def test_codes_are_computed_once_per_distinct_chunk_and_match_every_window(
    tmp_path: Path,
) -> None:
    demos, act_idx = _indices(tmp_path)
    model = tiny_vqbet()
    actions = torch.from_numpy(demos.actions)
    tables, index = fixed_target_tables(model, actions, act_idx)
    assert set(tables) == {"codes"} and index is not None
    assert index.shape == act_idx.shape[:2]
    # Overlapping windows share chunks: about one distinct chunk per step, not W x h.
    assert len(tables["codes"]) <= demos.obs.shape[0] + demos.n_episodes
    expected = model.tokenizer.encode(actions[torch.from_numpy(act_idx)])
    assert torch.equal(tables["codes"][index], expected)


def test_a_loss_given_its_fixed_targets_equals_the_loss_that_computes_them(
    tmp_path: Path,
) -> None:
    demos, act_idx = _indices(tmp_path)
    actions = torch.from_numpy(demos.actions)
    chunks = actions[torch.from_numpy(act_idx[:8])]
    vqbet = tiny_vqbet(offset_codes="true")
    fit = fit_data(demos, np.arange(demos.n_episodes), 2)
    bet = get_method("bet").build(
        get_method("bet").config_class(
            obs_window=3, chunk=2, bins=4, n_layer=1, n_head=2, n_embd=16, head_hidden=16
        ),
        6,
        2,
        fit,
        None,
    )
    for model, obs_dim in ((vqbet, 5), (bet, 6)):
        model.eval()
        obs = torch.randn(8, 3, obs_dim, generator=torch.Generator().manual_seed(0))
        tables, index = fixed_target_tables(model, actions, act_idx)
        fixed = {name: table[index[:8]] for name, table in tables.items()}
        loss, metrics = model.loss(obs, chunks, **fixed)
        again, again_metrics = model.loss(obs, chunks)
        assert float(loss.detach()) == float(again.detach()) and metrics == again_metrics


def test_a_model_without_fixed_targets_gets_none(tmp_path: Path) -> None:
    demos, act_idx = _indices(tmp_path)
    fit = fit_data(demos, np.arange(demos.n_episodes), 2)
    bc = get_method("bc").build(
        BCConfig(obs_window=3, chunk=2, hidden=8, layers=1), 6, 2, fit, None
    )
    assert fixed_target_tables(bc, torch.from_numpy(demos.actions), act_idx) == ({}, None)


def test_distinct_rows_when_a_first_index_does_not_name_its_row() -> None:
    rows = np.array([[0, 1], [0, 2], [3, 4], [0, 1]])
    unique, inverse = _distinct_rows(rows)
    assert len(unique) == 3 and np.array_equal(unique[inverse], rows)
    chunks = np.array([[5, 6], [2, 3], [5, 6]])  # named by their first index
    unique, inverse = _distinct_rows(chunks)
    assert np.array_equal(unique, [[2, 3], [5, 6]]) and list(inverse) == [1, 0, 1]


def test_encoding_the_targets_advances_a_progress_bar_to_every_distinct_chunk(
    tmp_path: Path, monkeypatch
) -> None:
    import contextlib

    import vqbet_cli.train.targets as targets

    demos, act_idx = _indices(tmp_path)
    seen: list[tuple[str, int]] = []
    advanced: list[int] = []

    class Handle:
        def advance(self, amount: float = 1) -> None:
            advanced.append(int(amount))

    @contextlib.contextmanager
    def recording_bar(description: str, total: int):
        seen.append((description, total))
        yield Handle()

    monkeypatch.setattr(targets, "progress_bar", recording_bar)
    monkeypatch.setattr(targets, "ENCODE_BATCH", 7)
    tables, _ = fixed_target_tables(tiny_vqbet(), torch.from_numpy(demos.actions), act_idx)
    distinct = len(tables["codes"])
    assert seen == [("encoding targets", distinct)]
    assert sum(advanced) == distinct and len(advanced) == -(-distinct // 7)
