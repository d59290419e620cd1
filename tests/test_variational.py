"""The variational refinement (udf_lib.variational) against analytic truths: a textured image
moved by a known sub-pixel shift, the same image twice, and its place in Figure 2."""

import math

import pytest
import torch

from udf_lib.models.networks import build_networks
from udf_lib.pipeline import Figure2Plan, run_figure2
from udf_lib.train_config import TrainConfig
from udf_lib.variational import VariationalWeights, refine_disparity, refine_flow
from udf_lib.warp import occlusion_mask

H, W = 64, 96
#: a high-contrast texture: 24 plane waves of 5-26 px wavelength with random directions
_G = torch.Generator().manual_seed(3)
_KX, _KY = ((torch.rand(24, generator=_G) * 2 - 1) * 1.2 for _ in range(2))
_PHASE = torch.rand(24, generator=_G) * 2 * math.pi


def texture(dx: float = 0.0, dy: float = 0.0) -> torch.Tensor:
    """``(1, 3, H, W)`` the analytic texture sampled at ``(x + dx, y + dy)``: pixel ``x`` of
    ``texture()`` is found at ``x - (dx, dy)`` here, so the flow to this image is ``(-dx, -dy)``."""
    y, x = torch.meshgrid(torch.arange(H, dtype=torch.float64) + dy,
                          torch.arange(W, dtype=torch.float64) + dx, indexing="ij")
    waves = sum(torch.sin(_KX[i] * x + _KY[i] * y + _PHASE[i]) for i in range(len(_KX)))
    v = 0.5 + 0.25 * waves / math.sqrt(len(_KX))
    return v.clamp(0, 1).float().expand(1, 3, H, W).clone()


def interior(t: torch.Tensor, border: int = 10) -> torch.Tensor:
    return t[..., border:-border, border:-border]


#: image 2 is image 1 moved by (-1.6, +0.7) px: the true flow everywhere
IMG1, IMG2 = texture(), texture(1.6, -0.7)
TRUTH = torch.tensor([-1.6, 0.7]).view(1, 2, 1, 1).expand(1, 2, H, W)
BLOCK = (slice(None), slice(None), slice(24, 40), slice(40, 56))


def block_error(flow: torch.Tensor) -> float:
    return float((flow - TRUTH).norm(dim=1, keepdim=True)[BLOCK].mean())


def test_refine_flow_removes_noise_from_the_true_flow():
    noisy = TRUTH + 0.5 * torch.randn(1, 2, H, W, generator=torch.Generator().manual_seed(0))
    refined = refine_flow(IMG1, IMG2, noisy)
    before = interior((noisy - TRUTH).norm(dim=1)).mean()
    after = interior((refined - TRUTH).norm(dim=1)).mean()
    assert after < 0.2 * before, (before, after)


def test_refine_flow_pulls_a_wrong_patch_towards_the_match_by_its_data_terms():
    # a 16 x 16 patch off by 1 px: the smoothness alone hardly moves it, the data terms do
    start = TRUTH.clone()
    start[BLOCK] += torch.tensor([0.8, -0.6]).view(1, 2, 1, 1)
    refined = refine_flow(IMG1, IMG2, start)
    smooth_only = refine_flow(IMG1, IMG2, start, VariationalWeights(delta=0.0, gamma=0.0))
    assert block_error(refined) < 0.9 * block_error(start)
    assert block_error(refined) < block_error(smooth_only) - 0.1
    assert interior((refined - TRUTH).norm(dim=1)).mean() < 0.1     # the rest stays right


def test_more_iterations_converge_further_on_a_constant_offset():
    start = TRUTH + torch.tensor([0.6, -0.5]).view(1, 2, 1, 1)
    few = refine_flow(IMG1, IMG2, start)
    many = refine_flow(IMG1, IMG2, start, VariationalWeights(fixed_point_iterations=20))
    err = [float(interior((f - TRUTH).norm(dim=1)).mean()) for f in (start, few, many)]
    assert err[2] < err[1] < err[0] and err[2] < 0.7 * err[0], err


def test_refine_flow_keeps_the_same_image_still():
    img = texture()
    refined = refine_flow(img, img, torch.zeros(1, 2, H, W))
    assert refined.abs().max() < 1e-3


def test_refine_disparity_pulls_a_wrong_patch_towards_the_true_disparity():
    # the right image sees the scene 2.4 px further left: d = 2.4, the flow (-2.4, 0)
    left, right = texture(), texture(2.4, 0.0)
    start = torch.full((1, 1, H, W), 2.4)
    start[BLOCK] = 3.2
    refined = refine_disparity(left, right, start)
    assert refined.shape == (1, 1, H, W) and (refined >= 0).all()
    assert float((refined - 2.4).abs()[BLOCK].mean()) < 0.85 * 0.8
    assert float(interior((refined - 2.4).abs()).mean()) < 0.1


def test_refine_flow_refines_each_sample_of_a_batch_alone():
    start = torch.cat([TRUTH + 0.3, torch.zeros(1, 2, H, W)])
    img1, img2 = torch.cat([IMG1, IMG1]), torch.cat([IMG2, IMG1])
    both = refine_flow(img1, img2, start)
    for i in range(2):
        assert torch.allclose(both[i:i + 1], refine_flow(img1[i:i + 1], img2[i:i + 1],
                                                         start[i:i + 1]))
    assert both[1].abs().max() < 1e-3 and interior(both[0].norm(dim=0)).mean() > 1.0


def test_bad_shapes_get_one_clear_error():
    img = texture()
    with pytest.raises(ValueError, match=r"refine_flow: expected a \(1, 2, 64, 96\) field"):
        refine_flow(img, img, torch.zeros(1, 1, H, W))
    with pytest.raises(ValueError, match="refine_disparity: images must be"):
        refine_disparity(img, img[..., :32], torch.zeros(1, 1, H, W))
    with pytest.raises(ValueError, match="sor_iterations must be a whole number"):
        VariationalWeights(sor_iterations=0)


def _batch() -> dict:
    g = torch.Generator().manual_seed(0)
    batch = {k: torch.rand(1, 3, 32, 64, generator=g) for k in ("L1", "R1", "L2", "R2")}
    batch["K"] = torch.tensor([[[60.0, 0, 32], [0, 60.0, 16], [0, 0, 1]]])
    batch["baseline"] = torch.full((1,), 0.54)
    return batch


def test_figure2_refines_the_finest_outputs_before_the_depth_and_alignment():
    config = TrainConfig.preset("tutorial")
    for path in ("networks.flow.width", "networks.disp.width", "networks.pose.width"):
        config = config.set(path, 0.25)
    nets = build_networks(config, seed=0).eval()
    batch = _batch()
    plain = dict(flows="both", disparities="left", depth2=True, pose=True, align=True)
    base = run_figure2(nets, batch, Figure2Plan(**plain))
    out = run_figure2(nets, batch, Figure2Plan(**plain, variational=True))
    assert torch.allclose(out.flow12[0], refine_flow(batch["L1"], batch["L2"], base.flow12[0]))
    assert torch.allclose(out.flow21[0], refine_flow(batch["L2"], batch["L1"], base.flow21[0]))
    assert torch.allclose(out.disp1[0], refine_disparity(batch["L1"], batch["R1"],
                                                         base.disp1[0]))
    assert torch.equal(out.visible1[0], occlusion_mask(out.flow21[0]))
    assert not torch.allclose(out.depth1[0], base.depth1[0])      # the depth of the refined d
    for a, b in zip(out.flow12[1:], base.flow12[1:]):            # coarser scales untouched
        assert torch.equal(a, b)
    assert out.T12_refined is not None and out.region is not None


def test_the_refinement_is_for_prediction_only():
    with pytest.raises(ValueError, match="variational refinement has no gradient"):
        Figure2Plan(trainable=frozenset({"flow"}), variational=True)
