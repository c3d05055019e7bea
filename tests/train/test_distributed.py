"""Training on several processes (torch.distributed, gloo on this CPU): shards, the
codebooks' sums, per-process checkpoint state, and `vqbet train --nproc 2` end to end."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from vqbet_cli.artifacts.checkpoint import load_checkpoint, save_checkpoint
from vqbet_cli.artifacts.files import load_tensors
from vqbet_cli.data.demonstrations import BatchSampler
from vqbet_cli.distributed import World, rank_batch_size, state_digest
from vqbet_cli.errors import ArtifactError, UsageError
from vqbet_cli.models.rvq import EMACodebook


def test_each_process_samples_its_own_shard_and_one_process_samples_all() -> None:
    n, batch = 40, 5
    shards = [BatchSampler(n, batch, 7, World(rank, 2)) for rank in range(2)]
    seen = [torch.cat([s.next() for _ in range(4)]) for s in shards]  # one epoch each
    assert sorted(seen[0].tolist()) == list(range(0, n, 2))
    assert sorted(seen[1].tolist()) == list(range(1, n, 2))
    # One process draws exactly what the sampler drew before shards existed.
    single = BatchSampler(n, batch, 7)
    expected = torch.randperm(n, generator=torch.Generator().manual_seed(7))[:batch]
    assert torch.equal(single.next(), expected)


def test_a_batch_that_does_not_split_over_the_processes_is_refused() -> None:
    assert rank_batch_size(256, World(1, 4), "train.batch_size") == 64
    with pytest.raises(UsageError, match="train.batch_size 10 does not split over 4"):
        rank_batch_size(10, World(0, 4), "train.batch_size")


def test_the_state_digest_follows_every_weight_and_buffer() -> None:
    book = EMACodebook(4, 3)
    before = state_digest(book)
    assert state_digest(book) == before
    book.cluster_size[2] += 1e-6
    assert state_digest(book) != before


def _checkpoint_parts() -> tuple[torch.nn.Module, torch.optim.Optimizer]:
    model = torch.nn.Linear(3, 2)
    return model, torch.optim.AdamW(model.parameters())


def test_a_checkpoint_keeps_each_processs_sampler_and_gives_it_back(tmp_path: Path) -> None:
    model, optimizer = _checkpoint_parts()
    rank1 = {"sampler.pos": torch.tensor(11), "rng.torch": torch.get_rng_state()}
    saved = save_checkpoint(
        tmp_path, 5, model, optimizer, {"pos": torch.tensor(3)}, other_ranks=[rank1]
    )
    _, sampler0, _ = load_checkpoint(saved, model, optimizer, rank=0, processes=2)
    _, sampler1, _ = load_checkpoint(saved, model, optimizer, rank=1, processes=2)
    assert int(sampler0["pos"]) == 3 and int(sampler1["pos"]) == 11
    with pytest.raises(ArtifactError, match="written by a training on 2 process.*--nproc 2"):
        load_checkpoint(saved, model, optimizer)


def _ema_on_two_processes(rank: int, init: str, x: torch.Tensor, out: str) -> None:
    dist.init_process_group("gloo", init_method=init, rank=rank, world_size=2)
    torch.set_num_threads(1)
    book = EMACodebook(4, 3, dead_code_threshold=0.5)
    half = x[rank * 8 : (rank + 1) * 8]
    generator = torch.Generator().manual_seed(0)
    book.init_from(half, generator)
    for _ in range(3):
        book.ema_update(half, book.assign(half), generator)
    torch.save({k: v.clone() for k, v in book.state_dict().items()}, f"{out}.{rank}")
    dist.destroy_process_group()


def test_ema_codebooks_on_two_processes_equal_one_process_on_both_batches(
    tmp_path: Path,
) -> None:
    x = torch.randn(16, 3, generator=torch.Generator().manual_seed(1))
    out = str(tmp_path / "book")
    init = f"file://{tmp_path / 'rendezvous'}"
    mp.start_processes(
        _ema_on_two_processes, args=(init, x, out), nprocs=2, start_method="fork", join=True
    )
    ranks = [torch.load(f"{out}.{rank}") for rank in range(2)]
    single = EMACodebook(4, 3, dead_code_threshold=0.5)
    generator = torch.Generator().manual_seed(0)
    single.init_from(x, generator)
    for _ in range(3):
        # Each process assigns its own half; together they are the whole batch's codes.
        single.ema_update(x, single.assign(x), generator)
    for key, value in single.state_dict().items():
        assert torch.equal(ranks[0][key], ranks[1][key]), key
        torch.testing.assert_close(ranks[0][key], value, msg=key)


@pytest.mark.skipif(not dist.is_gloo_available(), reason="torch built without gloo")
def test_train_on_two_processes_gives_identical_ranks_and_resumes(
    cli, tmp_path: Path, tiny_data: Path, tiny_config: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("WORLD_SIZE", raising=False)
    whole = tmp_path / "whole"
    args = ("--data", tiny_data, "--config", tiny_config, "--device", "cpu", "--nproc", 2)
    result = cli("train", "--run", whole, *args)
    assert result.code == 0, result.stderr
    for stage in ("tokenizer", "policy"):
        training = json.loads((whole / stage / "metrics.json").read_text())["training"]
        assert training["processes"] == 2
        digests = training["rank_digests"]
        assert len(digests) == 2 and digests[0] == digests[1], stage
    # Each process kept its own sampler in the checkpoints.
    state = load_tensors(whole / "policy/checkpoints/step_0000020/state.safetensors")
    assert not torch.equal(state["sampler.order"], state["rank1.sampler.order"])

    # Interrupted after step 10: only that checkpoint and the log up to it are left.
    parts = tmp_path / "parts"
    shutil.copytree(whole, parts)
    for entry in (parts / "policy").iterdir():
        if entry.name not in ("checkpoints", "log.jsonl"):
            entry.unlink() if entry.is_file() else shutil.rmtree(entry)
    shutil.rmtree(parts / "policy/checkpoints/step_0000020")
    refused = cli("train", "--stage", "gpt", "--run", parts, "--resume", "--device", "cpu")
    assert refused.code != 0
    assert "written by a training on 2 process(es); resume it with --nproc 2" in refused.stderr
    resumed = cli(
        "train", "--stage", "gpt", "--run", parts, "--resume", "--device", "cpu", "--nproc", 2
    )
    assert resumed.code == 0, resumed.stderr
    a = load_tensors(whole / "policy/weights.safetensors")
    b = load_tensors(parts / "policy/weights.safetensors")
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key


def test_under_torchrun_a_run_must_be_named(
    cli, tiny_data: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(os.environ, "WORLD_SIZE", "2")
    monkeypatch.setitem(os.environ, "RANK", "0")
    result = cli("train", "--data", tiny_data, "--device", "cpu")
    assert result.code != 0
    assert result.stderr.strip().splitlines() == [
        "error: under torchrun, name the run with --run: every process trains it"
    ]
