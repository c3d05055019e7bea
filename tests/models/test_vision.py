"""Vision encoders: shapes, keypoints, crops, refusals, frozen weights, gradients, seeds."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from vqbet_cli.artifacts.files import save_tensors
from vqbet_cli.errors import ArtifactError, DataError, UsageError
from vqbet_cli.models.vision import (
    CompactCNN,
    EncoderConfig,
    EncoderConfigError,
    EncoderWeightsError,
    ImageEncoder,
    ImageError,
    ResNet18GN,
    SpatialSoftmax,
    count_parameters,
    spatial_expectation,
)


def _images(*shape: int, seed: int = 0) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (*shape, 3), generator=generator, dtype=torch.uint8)


def _config(**overrides: object) -> EncoderConfig:
    values: dict[str, object] = {"feature_dim": 8, "crop": 28, "image_size": (32, 32)}
    values.update(overrides)
    return EncoderConfig(**values)  # type: ignore[arg-type]


@pytest.fixture(autouse=True)
def _seeded() -> None:
    torch.manual_seed(0)


@pytest.mark.parametrize("kind", ["compact", "resnet18"])
def test_features_are_per_camera_concatenated_for_b_and_b_t_inputs(kind: str) -> None:
    # One ResNet, shared, to keep the test fast; the compact CNN one per camera. Images of
    # 40 px cropped to 36: the ResNet's smallest input with a 2x2 last map is 33.
    config = _config(kind=kind, shared=kind == "resnet18", image_size=(40, 40), crop=36)
    encoder = ImageEncoder(config, ["front", "wrist"])
    assert encoder.output_dim == 16
    flat = encoder({"front": _images(3, 40, 40), "wrist": _images(3, 40, 40, seed=1)})
    assert flat.shape == (3, 16) and flat.dtype == torch.float32
    windows = encoder({"front": _images(2, 4, 40, 40), "wrist": _images(2, 4, 40, 40)})
    assert windows.shape == (2, 4, 16)
    assert torch.isfinite(windows).all()


def test_a_window_is_encoded_frame_by_frame() -> None:
    encoder = ImageEncoder(_config(), ["cam"]).eval()
    window = _images(2, 3, 32, 32)
    together = encoder({"cam": window})
    alone = encoder({"cam": window[:, 1]})
    torch.testing.assert_close(together[:, 1], alone)


def test_the_resnet_is_resnet18_with_groupnorm_and_keypoints() -> None:
    net = ResNet18GN(feature_dim=64)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in net.modules())
    norms = [m for m in net.modules() if isinstance(m, torch.nn.GroupNorm)]
    assert norms and all(m.num_groups == m.num_channels // 16 for m in norms)
    assert [len(getattr(net, f"layer{i}")) for i in range(1, 5)] == [2, 2, 2, 2]
    assert net.keypoints.proj.in_channels == 512 and net.keypoints.num_keypoints == 32
    # torchvision's resnet18 without its fc layer holds 11,176,512 weights; GroupNorm has
    # as many as BatchNorm. Then the keypoint projection and the linear layer.
    assert count_parameters(net) == 11_176_512 + (512 * 32 + 32) + (64 * 64 + 64)
    assert "layer2.0.downsample.1.weight" in net.state_dict()


def test_the_compact_cnn_is_small() -> None:
    net = CompactCNN(feature_dim=64)
    assert count_parameters(net) == 139_040
    assert net(torch.rand(1, 3, 84, 84)).shape == (1, 64)


def test_spatial_softmax_finds_a_peak() -> None:
    features = torch.zeros(2, 3, 5, 9)
    peaks = [(0, 0), (4, 8), (2, 6)]  # (row, column) of each channel's peak
    for channel, (row, col) in enumerate(peaks):
        features[:, channel, row, col] = 100.0
    points = spatial_expectation(features)
    expected = torch.tensor([[-1 + 2 * col / 8, -1 + 2 * row / 4] for row, col in peaks])
    torch.testing.assert_close(points, expected.expand(2, 3, 2), atol=1e-5, rtol=0)

    layer = SpatialSoftmax(3, 3)
    with torch.no_grad():
        layer.proj.weight.copy_(torch.eye(3)[:, :, None, None])
        layer.proj.bias.zero_()
    out = layer(features)
    assert out.shape == (2, 6)
    torch.testing.assert_close(out, expected.flatten().expand(2, 6), atol=1e-5, rtol=0)


def test_spatial_softmax_of_a_flat_map_is_its_centre_and_its_temperature_can_learn() -> None:
    torch.testing.assert_close(spatial_expectation(torch.zeros(1, 1, 4, 6)), torch.zeros(1, 1, 2))
    learned = SpatialSoftmax(4, 2, learnable_temperature=True)
    assert "temperature" in dict(learned.named_parameters())
    learned(torch.randn(1, 4, 3, 3)).sum().backward()
    assert learned.temperature.grad is not None
    fixed = SpatialSoftmax(4, 2)
    assert "temperature" not in dict(fixed.named_parameters())
    assert "temperature" in fixed.state_dict()


def test_train_mode_crops_at_random_and_eval_mode_at_the_centre_with_one_shape() -> None:
    encoder = ImageEncoder(_config(crop=20), ["cam"])
    images = _images(16, 32, 32)
    train_crops = encoder._cropped(images, None)
    encoder.eval()
    eval_crops = encoder._cropped(images, None)
    assert train_crops.shape == eval_crops.shape == (16, 20, 20, 3)
    torch.testing.assert_close(eval_crops, images[:, 6:26, 6:26])
    # Each sample its own crop: some train crops are not the centre one.
    assert not torch.equal(train_crops, eval_crops)
    for sample, crop in zip(images, train_crops, strict=True):  # each is a window of its image
        windows = sample.unfold(0, 20, 1).unfold(1, 20, 1)  # (13, 13, 3, 20, 20)
        assert (windows.permute(0, 1, 3, 4, 2) == crop).flatten(2).all(-1).any()
    assert encoder({"cam": images}).shape == (16, 8)
    encoder.train()
    assert encoder({"cam": images}).shape == (16, 8)


def test_no_crop_keeps_the_whole_image() -> None:
    encoder = ImageEncoder(_config(crop=0), ["cam"])
    images = _images(2, 32, 32)
    assert torch.equal(encoder._cropped(images, None), images)
    assert _config(crop=0).input_size == (32, 32) and _config().input_size == (28, 28)


def test_a_shared_encoder_has_one_cameras_parameters() -> None:
    cameras = ["a", "b", "c"]
    shared = ImageEncoder(_config(shared=True), cameras)
    separate = ImageEncoder(_config(), cameras)
    one = count_parameters(CompactCNN(feature_dim=8))
    assert count_parameters(shared) == one
    assert count_parameters(separate) == 3 * one
    assert shared.output_dim == separate.output_dim == 24
    shared.eval()
    image = _images(1, 32, 32)
    out = shared({"a": image, "b": image, "c": image})
    torch.testing.assert_close(out[:, :8], out[:, 8:16])
    torch.testing.assert_close(out[:, :8], out[:, 16:])
    # Cameras are encoded in one pass, their features still in `camera_names` order.
    images = {name: _images(2, 32, 32, seed=seed) for seed, name in enumerate(cameras)}
    net = shared.network("a")
    alone = [net(images[c][:, 2:30, 2:30].permute(0, 3, 1, 2).float() / 255) for c in cameras]
    torch.testing.assert_close(shared(images), torch.cat(alone, dim=-1))


@pytest.mark.parametrize(
    ("images", "message"),
    [
        ({"wrist": _images(1, 32, 32)}, "camera 'front' missing from the observation"),
        (
            {"front": _images(1, 32, 30)},
            "camera 'front': images must be 32x32 (image_size), not 32x30",
        ),
        (
            {"front": torch.rand(1, 32, 32, 3)},
            "camera 'front': images must be uint8, not torch.float32",
        ),
        (
            {"front": _images(1, 32, 32)[..., :1]},
            "camera 'front': images must have 3 channels last",
        ),
        (
            {"front": _images(32, 32)},
            "camera 'front': images must be (B, H, W, 3) or (B, T, H, W, 3)",
        ),
        ({"front": _images(1, 32, 32).permute(0, 3, 1, 2)}, "images must have 3 channels last"),
    ],
)
def test_images_it_cannot_read_are_refused_in_one_line(
    images: dict[str, torch.Tensor], message: str
) -> None:
    encoder = ImageEncoder(_config(), ["front"])
    with pytest.raises(ImageError) as caught:
        encoder(images)
    text = str(caught.value)
    assert message in text and "\n" not in text
    assert isinstance(caught.value, ValueError) and isinstance(caught.value, DataError)


def test_cameras_with_different_batches_are_refused() -> None:
    encoder = ImageEncoder(_config(), ["a", "b"])
    with pytest.raises(ImageError, match="camera 'b': batch shape"):
        encoder({"a": _images(2, 32, 32), "b": _images(3, 32, 32)})


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"kind": "vit"}, "EncoderConfig.kind must be one of compact, resnet18, not 'vit'"),
        ({"feature_dim": 0}, "EncoderConfig.feature_dim must be an integer >= 1"),
        ({"feature_dim": 1.5}, "EncoderConfig.feature_dim must be an integer >= 1"),
        ({"crop": -1}, "EncoderConfig.crop must be an integer >= 0"),
        ({"crop": 100}, "EncoderConfig.crop (100) must not exceed the image's 96x96 size"),
        ({"image_size": (96,)}, "EncoderConfig.image_size must be two integers >= 1"),
        ({"image_size": (96, 0)}, "EncoderConfig.image_size must be two integers >= 1"),
        ({"shared": "yes"}, "EncoderConfig.shared must be true or false"),
        ({"frozen_weights": ""}, "EncoderConfig.frozen_weights must be a path"),
    ],
)
def test_config_fields_out_of_range_are_refused_by_name(
    fields: dict[str, object], message: str
) -> None:
    with pytest.raises(EncoderConfigError) as caught:
        EncoderConfig(**fields)  # type: ignore[arg-type]
    assert message in str(caught.value)
    assert isinstance(caught.value, ValueError) and isinstance(caught.value, UsageError)


@pytest.mark.parametrize(("kind", "side"), [("compact", 16), ("resnet18", 32)])
def test_images_too_small_for_the_keypoints_to_learn_are_refused(kind: str, side: int) -> None:
    with pytest.raises(EncoderConfigError, match=f"at least {side + 1} px a side"):
        EncoderConfig(kind=kind, image_size=(side, side), crop=0)
    EncoderConfig(kind=kind, image_size=(side + 1, side + 1), crop=0)


def test_config_defaults_and_a_yaml_list_image_size() -> None:
    config = EncoderConfig(image_size=[64, 80], crop=60)  # type: ignore[arg-type]
    assert config.image_size == (64, 80)
    default = EncoderConfig()
    assert (default.kind, default.crop, default.image_size) == ("compact", 84, (96, 96))
    assert EncoderConfig(frozen_weights=Path("w.safetensors")).frozen_weights == "w.safetensors"


@pytest.mark.parametrize("cameras", [["cam"], ["a", "b"]])
def test_bad_camera_names_are_refused(cameras: list[str]) -> None:
    bad = [[], ["a.b"], ["a", "a"]]
    for names in bad:
        with pytest.raises(EncoderConfigError):
            ImageEncoder(_config(), names)
    ImageEncoder(_config(), cameras)


def test_frozen_weights_round_trip(tmp_path: Path) -> None:
    trained = ImageEncoder(_config(), ["front", "wrist"]).eval()
    path = tmp_path / "encoder.safetensors"
    save_tensors(path, trained.network("front").state_dict())
    frozen = ImageEncoder(_config(frozen_weights=str(path), shared=True), ["front", "wrist"])
    frozen.train()  # the network stays in evaluation mode, the crop follows the encoder
    assert frozen.frozen and not frozen.networks.training and frozen.training
    assert count_parameters(frozen, trainable_only=True) == 0
    frozen.eval()
    images = {"front": _images(2, 32, 32), "wrist": _images(2, 32, 32, seed=3)}
    out = frozen(images)
    assert not out.requires_grad
    expected = trained.network("front")(
        images["front"][:, 2:30, 2:30].permute(0, 3, 1, 2).float() / 255
    )
    torch.testing.assert_close(out[:, :8], expected)

    per_camera = tmp_path / "cameras.safetensors"
    save_tensors(per_camera, dict(trained.networks.state_dict()))
    again = ImageEncoder(_config(frozen_weights=str(per_camera)), ["front", "wrist"]).eval()
    torch.testing.assert_close(again(images), trained(images))


def test_frozen_weights_that_do_not_fit_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "other.safetensors"
    save_tensors(path, CompactCNN(feature_dim=16).state_dict())
    with pytest.raises(EncoderWeightsError, match=r"head\.0\.weight has shape \(16, 64\)"):
        ImageEncoder(_config(frozen_weights=str(path)), ["cam"])
    save_tensors(path, ResNet18GN(feature_dim=8).state_dict())
    with pytest.raises(EncoderWeightsError, match="not the weights of a compact encoder") as caught:
        ImageEncoder(_config(frozen_weights=str(path)), ["cam"])
    assert "missing convs.0.bias, convs.0.weight" in str(caught.value) and "\n" not in str(
        caught.value
    )
    assert isinstance(caught.value, ArtifactError) and isinstance(caught.value, ValueError)
    partial = {f"a.{k}": v for k, v in CompactCNN(feature_dim=8).state_dict().items()}
    save_tensors(path, partial)
    with pytest.raises(EncoderWeightsError, match=r"\(missing b\.convs\.0\.bias, "):
        ImageEncoder(_config(frozen_weights=str(path)), ["a", "b"])
    with pytest.raises(ArtifactError, match="missing"):
        ImageEncoder(_config(frozen_weights=str(tmp_path / "absent.safetensors")), ["cam"])


@pytest.mark.parametrize("kind", ["compact", "resnet18"])
def test_gradients_reach_every_weight(kind: str) -> None:
    # 64x64 (crop 56): the ResNet's last map is 2x2; at 1x1 its keypoints would be constant.
    config = _config(kind=kind, feature_dim=4, image_size=(64, 64), crop=56)
    encoder = ImageEncoder(config, ["cam"])
    encoder({"cam": _images(2, 64, 64)}).square().sum().backward()
    for name, parameter in encoder.named_parameters():
        assert parameter.grad is not None and parameter.grad.abs().sum() > 0, name


def test_a_seed_repeats_the_crops() -> None:
    encoder = ImageEncoder(_config(crop=20), ["cam"])
    images = _images(8, 32, 32)
    first = encoder._cropped(images, torch.Generator().manual_seed(7))
    again = encoder._cropped(images, torch.Generator().manual_seed(7))
    other = encoder._cropped(images, torch.Generator().manual_seed(8))
    assert torch.equal(first, again) and not torch.equal(first, other)
    torch.manual_seed(3)
    global_first = encoder({"cam": images})
    torch.manual_seed(3)
    torch.testing.assert_close(encoder({"cam": images}), global_first)
    generator = torch.Generator().manual_seed(7)
    seeded = encoder({"cam": images}, generator=generator)
    generator.manual_seed(7)
    torch.testing.assert_close(encoder({"cam": images}, generator=generator), seeded)


def test_float64_networks_get_float64_images() -> None:
    encoder = ImageEncoder(_config(), ["cam"]).double()
    assert encoder({"cam": _images(1, 32, 32)}).dtype == torch.float64


@pytest.mark.parametrize("shared", [True, False])
def test_traced_networks_give_the_eager_features_at_any_batch_until_training(
    shared: bool,
) -> None:
    encoder = ImageEncoder(_config(shared=shared), ["front", "wrist"]).eval()
    images = {"front": _images(3, 32, 32), "wrist": _images(3, 32, 32, seed=1)}
    with torch.inference_mode():
        eager = encoder(images)
        assert encoder.trace_networks()
        assert set(encoder._graphs) == set(encoder.networks)
        traced = encoder(images)
        one = encoder({camera: batch[:1] for camera, batch in images.items()})
    torch.testing.assert_close(traced, eager, rtol=0, atol=1e-6)
    torch.testing.assert_close(one, eager[:1], rtol=0, atol=1e-6)
    assert "_graphs" not in "".join(encoder.state_dict())
    encoder.train()
    assert encoder._graphs == {}  # the weights may change from here on
