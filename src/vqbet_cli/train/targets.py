"""Training targets that do not change while the policy trains, computed once up front."""

from __future__ import annotations

import numpy as np
import torch

from vqbet_cli.console import progress_bar

ENCODE_BATCH = 8192  # chunks per call while computing the targets


@torch.no_grad()
def fixed_target_tables(
    model: torch.nn.Module, actions: torch.Tensor, act_idx: np.ndarray
) -> tuple[dict[str, torch.Tensor], torch.Tensor | None]:
    """`model.fixed_targets` of every distinct action chunk that `act_idx` (W, h, n) names,
    and for each (window, position) the row of its chunk, (W, h); ({}, None) for a model
    with no fixed targets. Overlapping windows share chunks, so there are about as many
    distinct chunks as steps, not W x h."""
    fixed = getattr(model, "fixed_targets", None)
    if (
        fixed is None
        or not len(act_idx)
        or not fixed(actions[torch.from_numpy(act_idx[:1, 0]).to(actions.device)])
    ):
        return {}, None
    unique, inverse = _distinct_rows(act_idx.reshape(-1, act_idx.shape[-1]))
    rows = torch.from_numpy(unique).to(actions.device)
    parts = []
    # Seconds on a large dataset (about 4 s for 1132 Kitchen episodes): worth a bar.
    with progress_bar("encoding targets", total=len(rows)) as bar:
        for start in range(0, len(rows), ENCODE_BATCH):
            batch = rows[start : start + ENCODE_BATCH]
            parts.append(fixed(actions[batch]))
            bar.advance(len(batch))
    tables = {name: torch.cat([part[name] for part in parts]) for name in parts[0]}
    index = torch.from_numpy(inverse.reshape(act_idx.shape[:2])).to(actions.device)
    return tables, index


def _distinct_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct rows of `rows` (N, n) and each row's place among them (N,)."""
    # A chunk is named by its first step (the rest follow it, clamped at the episode's end),
    # so sorting the first column finds the distinct chunks, far faster than sorting rows;
    # checked, with the rows themselves as the fallback.
    _, first, inverse = np.unique(rows[:, 0], return_index=True, return_inverse=True)
    if np.array_equal(rows[first][inverse], rows):
        return rows[first], inverse
    return np.unique(rows, axis=0, return_inverse=True)
