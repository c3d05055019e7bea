"""Policies over named observation parts: the encoder in front of each method's model,
end-to-end gradients, and inference that encodes only the newest step."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vqbet_cli.config import BCConfig, ObservationConfig, VQBeTConfig
from vqbet_cli.errors import DataError, UsageError
from vqbet_cli.models.methods import FitData, build_model, get_method
from vqbet_cli.models.observed import EncodedModel, FrameWindows
from vqbet_cli.models.policy import Policy, SamplingConfig
from vqbet_cli.models.vision import EncoderConfig

SIZE = 32


def observation(cameras: tuple[str, ...] = ("front", "wrist")) -> ObservationConfig:
    encoder = EncoderConfig(feature_dim=4, crop=28, image_size=(SIZE, SIZE), channels=(4, 4, 4, 4))
    return ObservationConfig(cameras=list(cameras), state=["agent_pos"], encoder=encoder)


def fit_data(rng: np.random.Generator, n: int = 40, chunk: int = 2) -> FitData:
    return FitData(
        obs=rng.normal(100, 10, (n, 2)).astype(np.float32),
        actions=rng.normal(0, 1, (n, 2)).astype(np.float32),
        chunks=rng.normal(0, 1, (n, chunk, 2)).astype(np.float32),
    )


def bc_model(obs_cfg: ObservationConfig | None = None) -> EncodedModel:
    torch.manual_seed(0)
    method = get_method("bc")
    cfg = method.checked(BCConfig(obs_window=3, chunk=2, hidden=16, layers=1))
    model = build_model(
        method, cfg, obs_cfg or observation(), 2, 2, fit_data(np.random.default_rng(0)), None
    )
    assert isinstance(model, EncodedModel)
    return model


def frames(rng: np.random.Generator, rows: int) -> np.ndarray:
    return rng.integers(0, 256, (rows, SIZE, SIZE, 3), dtype=np.uint8)


def test_the_state_parts_are_standardised_and_the_model_reads_identity_scaled_features() -> None:
    model = bc_model()
    assert model.encoder.output_dim == 2 * 4 + 2 == model.obs_dim
    assert model.encoder.state_normalizer.mean.abs().min() > 50  # fitted on the state rows
    assert torch.equal(model.model.obs_normalizer.mean, torch.zeros(model.obs_dim))
    assert torch.equal(model.model.obs_normalizer.std, torch.ones(model.obs_dim))


def test_training_reaches_the_encoder_and_each_distinct_frame_is_encoded_once() -> None:
    rng = np.random.default_rng(1)
    model = bc_model().train()
    seen: list[int] = []
    real = model.encoder.images.forward

    def counting(images, generator=None):  # type: ignore[no-untyped-def]
        seen.append(len(next(iter(images.values()))))
        return real(images, generator)

    model.encoder.images.forward = counting  # type: ignore[method-assign]
    # Two windows of 3 sharing two steps, the first padded at an episode's start: 4 frames.
    index = torch.tensor([[0, 0, 1], [1, 2, 3]])
    batch = FrameWindows(
        frames={c: torch.from_numpy(frames(rng, 4)) for c in ("front", "wrist")},
        index=index,
        state=torch.from_numpy(rng.normal(100, 10, (2, 3, 2)).astype(np.float32)),
    )
    loss, metrics = model.loss(batch, torch.zeros(2, 3, 2, 2))
    loss.backward()
    assert seen == [4]
    assert np.isfinite(metrics["loss"])
    for name, parameter in model.encoder.named_parameters():
        assert parameter.grad is not None and parameter.grad.abs().sum() > 0, name


def parts(rng: np.random.Generator, rows: int) -> dict[str, np.ndarray]:
    return {
        "front": frames(rng, rows),
        "wrist": frames(rng, rows),
        "agent_pos": rng.normal(100, 10, (rows, 2)).astype(np.float32),
    }


def test_act_encodes_only_the_newest_step_and_keeps_the_windows_features() -> None:
    rng = np.random.default_rng(2)
    policy = Policy(bc_model(), {"env": "pusht-2cam"}, SamplingConfig(seed=0))
    policy.reset(2)
    encoded: list[int] = []
    real = policy.encoder.images.forward

    def counting(images, generator=None):  # type: ignore[no-untyped-def]
        encoded.append(len(images["front"]))
        return real(images, generator)

    policy.encoder.images.forward = counting  # type: ignore[method-assign]
    steps = [parts(rng, 2) for _ in range(5)]
    for step in steps:
        action = policy.act_batch(step)
        assert action.shape == (2, 2) and np.isfinite(action).all()
    assert encoded == [2] * 5  # one encoder pass per step, of that step's frames only
    # The history holds the last 3 steps' features, as encoding the whole window would.
    with torch.inference_mode():
        whole = [
            policy.encoder(
                {c: torch.from_numpy(s[c]) for c in ("front", "wrist")},
                torch.from_numpy(s["agent_pos"]),
            ).numpy()
            for s in steps[-3:]
        ]
    np.testing.assert_allclose(policy._history, np.stack(whole, axis=1), rtol=0, atol=1e-12)


def test_act_takes_one_steps_parts() -> None:
    rng = np.random.default_rng(3)
    policy = Policy(bc_model(), {"env": "pusht-2cam"})
    step = {name: value[0] for name, value in parts(rng, 1).items()}
    assert policy.act(step).shape == (2,)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda o: o.pop("wrist"), r"observation part\(s\) wrist missing"),
        (lambda o: o.update(front=o["front"].astype(np.float32)), "must be uint8"),
        (lambda o: o.update(front=o["front"][:, :8]), f"must be {SIZE}x{SIZE}"),
        (lambda o: o.update(agent_pos=o["agent_pos"][:, :1]), "hold 1 numbers"),
        (lambda o: o.update(agent_pos=o["agent_pos"] * np.nan), "NaN"),
    ],
)
def test_an_observation_that_does_not_fit_is_refused_in_one_line(change, message) -> None:  # type: ignore[no-untyped-def]
    policy = Policy(bc_model(), {"env": "pusht-2cam"})
    obs = parts(np.random.default_rng(4), 1)
    change(obs)
    with pytest.raises(DataError, match=message) as caught:
        policy.act_batch(obs)
    assert "\n" not in str(caught.value)


def test_a_vector_is_refused_by_a_policy_over_parts() -> None:
    policy = Policy(bc_model(), {"env": "pusht-2cam"})
    with pytest.raises(DataError, match="named observation parts"):
        policy.act_batch(np.zeros((1, 10), dtype=np.float32))


def test_vqbet_over_parts_samples_codes() -> None:
    from vqbet_cli.config import TokenizerConfig
    from vqbet_cli.models.tokenizer import ActionTokenizer

    rng = np.random.default_rng(5)
    tok = ActionTokenizer(
        TokenizerConfig(chunk=2, layers=2, codebook_size=4, latent_dim=8, hidden_dim=8), 2
    )
    cfg = VQBeTConfig(obs_window=2, n_layer=1, n_head=2, n_embd=8, head_hidden=8)
    model = build_model(get_method("vqbet"), cfg, observation(), 2, 2, fit_data(rng), tok)
    policy = Policy(model, {"env": "pusht-2cam"}, SamplingConfig(seed=1))
    policy.reset(3)
    for _ in range(3):
        assert policy.act_batch(parts(rng, 3)).shape == (3, 2)
    assert policy.last_codes is not None and policy.last_codes.shape == (3, 2)


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"cameras": ["img"], "state": ["img"]}, "more than once"),
        ({"state": ["agent_pos"]}, "beside cameras"),
        ({"cameras": "img"}, "list of store keys"),
    ],
)
def test_observation_configs_that_cannot_work_are_refused(fields, message) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(UsageError, match=message):
        ObservationConfig(**fields).validate()


@pytest.mark.parametrize("name", ["diffusion-c", "diffusion-t", "bet"])
def test_every_baseline_trains_and_acts_behind_the_same_encoder(name: str) -> None:
    from vqbet_cli.config import RunConfig

    rng = np.random.default_rng(6)
    method = get_method(name)
    section = getattr(RunConfig(), method.section)
    fields = {"obs_window": 2, "chunk": 2}
    if name.startswith("diffusion"):
        fields.update(hidden=16, groups=4, n_layer=1, n_head=2, train_steps=10, inference_steps=2)
    else:
        fields.update(bins=3, n_layer=1, n_head=2, n_embd=8, head_hidden=8)
    cfg = method.checked(type(section)(**{**vars(section), **fields}))
    model = build_model(method, cfg, observation(), 2, 2, fit_data(rng), None)
    batch = FrameWindows(
        frames={c: torch.from_numpy(frames(rng, 4)) for c in ("front", "wrist")},
        index=torch.tensor([[0, 1], [2, 3]]),
        state=torch.from_numpy(rng.normal(100, 10, (2, 2, 2)).astype(np.float32)),
    )
    chunks = torch.zeros(2, 2, 2, 2)
    fixed = {
        key: value.view(2, 2, *value.shape[1:])
        for key, value in model.fixed_targets(chunks.flatten(0, 1)).items()
    }
    loss, _ = model.loss(batch, chunks, **fixed)
    loss.backward()
    grads = [p.grad for p in model.encoder.parameters() if p.requires_grad]
    assert any(g is not None and g.abs().sum() > 0 for g in grads)
    policy = Policy(model, {"env": "pusht-2cam"}, SamplingConfig(seed=0))
    policy.reset(2)
    for _ in range(3):
        assert np.isfinite(policy.act_batch(parts(rng, 2))).all()


def test_a_fast_policy_acts_through_traced_image_networks_as_the_eager_one() -> None:
    rng = np.random.default_rng(4)
    model = bc_model()
    fast, eager = (
        Policy(model, {"env": "pusht-2cam"}, fast=f, dtype="float64") for f in (True, False)
    )
    assert fast.encoder.images._graphs and not eager.encoder.images._graphs
    for step in [parts(rng, 1) for _ in range(4)]:
        np.testing.assert_allclose(fast.act_batch(step), eager.act_batch(step), atol=1e-9)
