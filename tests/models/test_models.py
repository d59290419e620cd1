"""udf_lib.models: PWC-Flow, PWC-Disp and MotionNet — shapes and units at any input size, the
original's layer sizes, sign constraints, gradients, bf16 / channels_last, and a learning smoke
test on synthetic shifted textures."""
import pytest
import torch
import torch.nn.functional as F

from udf_lib.geometry import pose_vec_to_mat
from udf_lib.models import (MotionNet, PWCDisp, PWCDispConfig, PWCFlow, PWCFlowConfig,
                            cost_volume_1d, count_parameters, disparity_flows,
                            normalised_disparity, output_sizes)
from udf_lib.models.pwc import fitted_size, resize_flow
from udf_lib.warp import backward_warp

SIZES = [(37, 100), (64, 64), (128, 416)]


def _images(b, h, w, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(b, 3, h, w, generator=g), torch.rand(b, 3, h, w, generator=g)


def _texture(b, h, w, g):
    """Random smooth RGB textures in [0, 1]: bilinear upsampled noise at 1/2, 1/4, 1/8 size."""
    t = sum(F.interpolate(torch.rand(b, 3, h >> k, w >> k, generator=g), size=(h, w),
                          mode="bilinear", align_corners=False) for k in (1, 2, 3))
    lo, hi = t.amin((1, 2, 3), keepdim=True), t.amax((1, 2, 3), keepdim=True)
    return (t - lo) / (hi - lo)


def _shifted_pairs(b, size, max_shift, g):
    """(img1, img2, flow): img2 is img1's texture moved by an integer (u, v), so F12 = (u, v)."""
    m = max_shift
    t = _texture(b, size + 2 * m, size + 2 * m, g)
    uv = torch.randint(-m, m + 1, (b, 2), generator=g)
    img1 = t[:, :, m:m + size, m:m + size]
    img2 = torch.stack([t[i, :, m - v:m - v + size, m - u:m - u + size]
                        for i, (u, v) in enumerate(uv.tolist())])
    return img1, img2, uv.float()


# ----------------------------------------------------------------------------- shapes and units

@pytest.mark.parametrize("h, w", SIZES)
def test_output_shapes_at_any_size(h, w):
    img1, img2 = _images(2, h, w)
    want = [(2, 2, hs, ws) for hs, ws in output_sizes(h, w)]
    assert want[0][2:] == (h, w)
    with torch.no_grad():
        assert [tuple(f.shape) for f in PWCFlow()(img1, img2)] == want
        assert [tuple(d.shape) for d in PWCDisp()(img1, img2)] == want
        assert tuple(MotionNet()(img1, img2).shape) == (2, 6)


def test_paper_preset_shapes():
    img1, img2 = _images(1, 64, 96)
    with torch.no_grad():
        flows = PWCFlow("paper")(img1, img2)
    assert [tuple(f.shape[-2:]) for f in flows] == [(64, 96), (32, 48), (16, 24), (8, 12)]


@pytest.mark.parametrize("preset", ["paper", "tutorial"])
def test_outputs_are_in_pixels_of_their_scale(preset):
    """The network sees a 37 x 100 input resized to the fitted size (32 x 96 or 64 x 128): a
    motion of (mx, my) pixels of that size everywhere is (mx W / Wn, my H / Hn) / 2**s pixels at
    scale s of the input, whatever level it is read from."""
    net = PWCFlow(preset)
    finest, levels = net.config.finest_level, net.config.num_levels
    h, w = 37, 100
    hn, wn = fitted_size(h, w, net.config.multiple)
    assert (hn, wn) == {"paper": (64, 128), "tutorial": (32, 96)}[preset]
    motion = torch.tensor([12.0, -8.0]).view(1, 2, 1, 1)
    flows = {l: (motion / 2 ** l).expand(2, 2, hn >> l, wn >> l)
             for l in range(finest, levels + 1)}
    outs = net.flow.outputs(flows, (h, w))
    in_input = motion * torch.tensor([w / wn, h / hn]).view(1, 2, 1, 1)
    for s, (out, size) in enumerate(zip(outs, output_sizes(h, w))):
        assert tuple(out.shape[-2:]) == size
        torch.testing.assert_close(out, (in_input / 2 ** s).expand_as(out))


def test_fitted_size_is_the_nearest_multiple():
    assert fitted_size(128, 416, 32) == (128, 416)
    assert fitted_size(132, 420, 32) == (128, 416)
    assert fitted_size(144, 100, 32) == (160, 96)   # halves round up
    assert fitted_size(8, 8, 32) == (32, 32)        # at least one coarsest cell


@pytest.mark.parametrize("net_class", [PWCFlow, PWCDisp])
def test_an_input_off_the_multiple_sees_the_image_border(net_class):
    """Height bug: a 416 x 132 input was padded with 28 replicated rows to 160, so the
    network's bottom border lay 28 rows below the image's. Now the pyramid sees the input resized
    to 416 x 128, and the result is that of the hand-resized input, resized back (values too; the
    two interpolation orders differ by far less than 0.05 px). The network is seeded: unseeded,
    its random weights came from whatever the tests before it had drawn, and their output scale
    with them (the orders' difference grows with it: 0.063 px once, after new
    tests had run before it)."""
    torch.manual_seed(0)
    net = net_class("tutorial").eval()
    finest_flow = (lambda a, b: net(a, b)[0]) if net_class is PWCFlow else \
        (lambda a, b: net.flows(a, b)[0][0])   # PWC-Disp: its left -> right flow (-d_L, 0)
    seen = []
    net.pyramid.register_forward_pre_hook(lambda module, args: seen.append(args[0]))
    img1, img2 = _images(1, 132, 416, seed=3)
    fitted = [F.interpolate(x, size=(128, 416), mode="bilinear", align_corners=False)
              for x in (img1, img2)]
    with torch.no_grad():
        got = finest_flow(img1, img2)
        want = resize_flow(finest_flow(*fitted), (132, 416))
    assert tuple(seen[0].shape) == (2, 3, 128, 416)
    torch.testing.assert_close(seen[0], seen[1])
    torch.testing.assert_close(got, want, atol=0.05, rtol=0.0)


def test_resize_flow_span_keeps_pooled_pixel_centres():
    """A level covering 10.5 pooled rows (an odd input halved) is sampled at those rows' centres:
    a ramp v = row index of the level (in pixels) comes out at the pooled rows' positions."""
    h_in = 7
    rows = torch.arange(h_in, dtype=torch.float32)
    ramp = torch.stack([torch.zeros(h_in), rows]).view(1, 2, h_in, 1).expand(1, 2, h_in, 3)
    out = resize_flow(ramp, (10, 3), span=(10.5, 3.0))
    # output row i is at level position (i + 0.5) * 7 / 10.5 - 0.5 (clamped at 0), the values
    # scaled by 10.5 / 7
    want = (((torch.arange(10.0) + 0.5) * (h_in / 10.5) - 0.5).clamp(min=0.0)
            * (10.5 / h_in))
    torch.testing.assert_close(out[0, 1, :, 0], want)


@pytest.mark.parametrize("mode", ["half_pixel", "tf_legacy"])
def test_resize_flow_scales_values(mode):
    flow = torch.randn(2, 2, 1, 1).expand(2, 2, 5, 7)
    out = resize_flow(flow, (20, 14), mode)
    torch.testing.assert_close(out, (flow[:, :, :1, :1] * torch.tensor([2.0, 4.0]).view(1, 2, 1, 1))
                               .expand(2, 2, 20, 14))


def test_tf_legacy_resize_is_asymmetric():
    """TF1 legacy bilinear: output pixel i samples input position i * in / out."""
    x = torch.arange(4.0).view(1, 1, 1, 4).expand(1, 2, 1, 4)
    out = resize_flow(x, (1, 8), "tf_legacy") / 2.0  # undo the x-value scaling of channel 0
    torch.testing.assert_close(out[0, 0, 0], torch.tensor([0, .5, 1, 1.5, 2, 2.5, 3, 3]))


# ------------------------------------------------------------------ the original's layer sizes

def test_paper_preset_is_the_original():
    assert PWCFlowConfig.preset("paper") == PWCFlowConfig()
    net, disp = PWCFlow("paper"), PWCDisp("paper")
    assert [lvl[1][0].out_channels for lvl in net.pyramid.levels] == [16, 32, 64, 96, 128, 192]
    assert [lvl[0][0].stride for lvl in net.pyramid.levels] == [(2, 2)] * 6
    # decoder input channels (original_code_notes §1.4): CV (81 / 9) + f1 + up-flow
    flow_in = {l: net.flow.decoders[str(l)].c1[0].in_channels for l in range(2, 7)}
    assert flow_in == {6: 81, 5: 211, 4: 179, 3: 147, 2: 115}
    disp_in = {l: disp.left.decoders[str(l)].c1[0].in_channels for l in range(2, 7)}
    assert disp_in == {6: 9, 5: 138, 4: 106, 3: 74, 2: 42}
    dec = net.flow.decoders["2"]
    assert [dec.c1[0].out_channels, dec.c2[0].out_channels, dec.c3[0].in_channels,
            dec.c4[0].in_channels, dec.c5[0].in_channels, dec.out.in_channels] == \
        [128, 128, 256, 224, 160, 96]
    ctx = [m for m in net.flow.context.modules() if isinstance(m, torch.nn.Conv2d)]
    assert ctx[0].in_channels == 34 and disp.left.context.net[0][0].in_channels == 33
    assert [m.dilation[0] for m in ctx] == [1, 2, 4, 8, 16, 1, 1]
    assert [m.out_channels for m in ctx] == [128, 128, 128, 96, 64, 32, 2]
    pose = [m for m in MotionNet("paper").modules() if isinstance(m, torch.nn.Conv2d)]
    assert [m.out_channels for m in pose[:-1:2]] == [16, 32, 64, 128, 256, 256, 256]
    assert [m.kernel_size[0] for m in pose[:-1:2]] == [7, 5, 3, 3, 3, 3, 3]
    assert pose[-1].kernel_size == (1, 1) and pose[-1].out_channels == 6
    assert count_parameters(PWCFlow("tutorial")) < count_parameters(net) / 4


def test_config_errors():
    with pytest.raises(ValueError, match="unknown preset"):
        PWCFlow("huge")
    with pytest.raises(TypeError, match="PWCFlowConfig"):
        PWCFlow(PWCDispConfig())
    with pytest.raises(ValueError, match="finest_level"):
        PWCFlowConfig(num_levels=4)
    with pytest.raises(ValueError, match="img2"):
        PWCFlow()(torch.rand(1, 3, 32, 32), torch.rand(1, 1, 32, 32))


# ------------------------------------------------------------------------------------ PWC-Disp

@pytest.mark.parametrize("preset", ["paper", "tutorial"])
def test_disparity_never_negative_and_flow_signs(preset):
    torch.manual_seed(0)
    net = PWCDisp(preset)
    left, right = _images(2, 37, 100, seed=3)
    with torch.no_grad():
        flow_lr, flow_rl = net.flows(left, right)
        disps = net(left, right)
    for lr, rl, d in zip(flow_lr, flow_rl, disps):
        assert (lr[:, 0] <= 0).all() and (rl[:, 0] >= 0).all()
        assert (lr[:, 1] == 0).all() and (rl[:, 1] == 0).all()
        assert (d >= 0).all()
        torch.testing.assert_close(d, torch.cat([-lr[:, :1], rl[:, :1]], 1))
    assert (flow_lr[0][:, 0] < 0).any() and (flow_rl[0][:, 0] > 0).any()  # not all clamped


def test_left_disparity_equals_channel_0_of_forward():
    torch.manual_seed(1)
    net = PWCDisp("tutorial")
    left, right = _images(2, 37, 100, seed=4)
    with torch.no_grad():
        full, alone = net(left, right), net.left_disparity(left, right)
    assert len(alone) == 4
    for d, a in zip(full, alone):
        assert a.shape == d[:, :1].shape
        torch.testing.assert_close(a, d[:, :1])
    assert (alone[0] > 0).any()


def test_shifted_stereo_pair_sign():
    """right(u) = left(u + d) (the right camera sits to the right): disparity d > 0, the match of
    a left pixel lies at u - d, the 1-D cost volume peaks at dx = -d, and warping the right
    image with disparity_flows' left->right flow (-d, 0) gives back the left image."""
    d = 3
    g = torch.Generator().manual_seed(0)
    scene = _texture(2, 32, 64 + d, g)
    left, right = scene[..., :64], scene[..., d:]
    disp = torch.full((2, 2, 32, 64), float(d))
    flow_lr, flow_rl = disparity_flows(disp)
    assert (flow_lr[:, 0] == -d).all() and (flow_rl[:, 0] == d).all()
    rebuilt, _ = backward_warp(right, flow_lr)
    torch.testing.assert_close(rebuilt[..., d:], left[..., d:])
    feat_l, feat_r = (x - x.mean((2, 3), keepdim=True) for x in (left, right))
    cv = cost_volume_1d(feat_l, feat_r)
    assert cv[..., 4:-4].mean((0, 2, 3)).argmax().item() == 4 - d
    torch.testing.assert_close(normalised_disparity(disp), disp / 64)


# ---------------------------------------------------------------------------------- MotionNet

def test_motion_net_scales_rotation_and_gives_T12():
    net = MotionNet()
    with torch.no_grad():
        net.pose.weight.zero_()
        net.pose.bias.copy_(torch.tensor([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]))
    img1, img2 = _images(3, 40, 50)
    pose = net(img1, img2)
    torch.testing.assert_close(pose, torch.tensor([[1.0, 2.0, 3.0, 0.04, 0.05, 0.06]] * 3))
    torch.testing.assert_close(net.T12(img1, img2), pose_vec_to_mat(pose))


# ------------------------------------------------------------------- gradients, bf16, layout

@pytest.mark.parametrize("cls, preset", [(PWCFlow, "tutorial"), (PWCFlow, "paper"),
                                         (PWCDisp, "tutorial"), (MotionNet, "tutorial")])
def test_every_parameter_gets_a_gradient(cls, preset):
    torch.manual_seed(0)
    net = cls(preset)
    img1, img2 = _images(2, 64, 64)
    out = net(img1, img2)
    loss = sum(o.square().mean() for o in out) if isinstance(out, list) else out.square().sum()
    loss.backward()
    missing = [n for n, p in net.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert not missing


@pytest.mark.parametrize("cls", [PWCFlow, PWCDisp, MotionNet])
def test_bf16_autocast_and_channels_last_close_to_fp32(cls):
    torch.manual_seed(0)
    net = cls("tutorial")
    img1, img2 = _images(2, 64, 96, seed=1)
    with torch.no_grad():
        ref = net(img1, img2)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            low = net(img1, img2)
        net_cl = net.to(memory_format=torch.channels_last)
        cl = net_cl(img1.contiguous(memory_format=torch.channels_last),
                    img2.contiguous(memory_format=torch.channels_last))
    as_list = (lambda x: x if isinstance(x, list) else [x])
    for r, lo, c in zip(as_list(ref), as_list(low), as_list(cl)):
        scale = r.abs().max()
        assert scale > 0
        assert (lo.float() - r).abs().max() < 0.1 * scale
        assert (c - r).abs().max() < 1e-4 * scale


# ------------------------------------------------------------------------------ learning test

def test_pwc_flow_learns_constant_shifts():
    """450 Adam steps of supervised multi-scale EPE regression on 64 x 64 textures moved by a
    random integer flow in [-12, 12]^2 bring the EPE well below that of zero flow."""
    torch.manual_seed(1)
    g = torch.Generator().manual_seed(1)
    net = PWCFlow("tutorial")
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    img1, img2, uv = _shifted_pairs(16, 64, 12, g)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small tensors: one thread is as fast, deterministic, and robust
    try:                      # on a shared CPU
        for _ in range(450):
            a, b, target = _shifted_pairs(8, 64, 12, g)
            loss = sum((f - target[:, :, None, None] / 2 ** s).norm(dim=1).mean()
                       for s, f in enumerate(net(a, b)))
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            epe = (net(img1, img2)[0] - uv[:, :, None, None]).norm(dim=1).mean()
    finally:
        torch.set_num_threads(threads)
    zero_epe = uv.norm(dim=1).mean()
    assert epe < 0.7 * zero_epe, (epe, zero_epe)


def test_motion_net_sees_an_input_off_the_multiple_at_its_fitted_size():
    """MotionNet on a 416 x 132 input, off the multiple it is fitted to, gets the pose of the
    input resized to 128 rows (run as it is, its last stride-2 level would hold 2 rows, the
    second mostly padding, where 128 gives 1)."""
    net = MotionNet("tutorial").eval()
    img1, img2 = _images(2, 132, 416, seed=4)
    fitted = [F.interpolate(x, size=(128, 416), mode="bilinear", align_corners=False)
              for x in (img1, img2)]
    with torch.no_grad():
        torch.testing.assert_close(net(img1, img2), net(*fitted))


def _horizontal_flow_net(seed: int = 0) -> PWCFlow:
    """A random tutorial PWC-Flow whose vertical flow is identically zero and that ignores the
    cost volume's dy != 0 rows: a horizontal flow network, the case where PWC-Disp started by
    :func:`init_from_flow` must compute exactly the same flow."""
    torch.manual_seed(seed)
    net = PWCFlow("tutorial", prediction_gain=1.0)
    r = net.config.search_radius
    middle = list(range(r * (2 * r + 1), (r + 1) * (2 * r + 1)))
    cv = (2 * r + 1) ** 2
    off_rows = [c for c in range(cv) if c not in middle]
    with torch.no_grad():
        for dec in net.flow.decoders.values():
            w = dec.c1[0].weight
            w[:, off_rows] = 0
            if w.shape[1] > cv:          # the up-sampled flow's vertical channel is the last
                w[:, -1] = 0
            dec.out.weight[1] = 0
            dec.out.bias[1] = 0
        ctx = [m for m in net.flow.context.modules() if isinstance(m, torch.nn.Conv2d)]
        ctx[0].weight[:, 1] = 0
        ctx[-1].weight[1] = 0
        ctx[-1].bias[1] = 0
    return net.eval()


def test_disp_from_flow_computes_the_flows_horizontal_matching():
    from udf_lib.models.pwc_disp import init_from_flow
    flow = _horizontal_flow_net()
    disp = PWCDisp("tutorial")
    init_from_flow(disp, flow)
    disp.eval()
    torch.manual_seed(1)
    left, right = torch.rand(2, 1, 3, 64, 128).unbind(0)
    with torch.no_grad():
        f_lr = flow(left, right)
        f_rl = flow(right, left)
        assert float(f_lr[0][:, 1].abs().max()) == 0.0
        for c2f in (disp.left, disp.right):     # without the sign clamps: the same network
            c2f.sign = None
        d_lr, d_rl = disp.flows(left, right)
    for a, b in zip(f_lr, d_lr):
        torch.testing.assert_close(b, a, atol=1e-5, rtol=1e-4)
    for a, b in zip(f_rl, d_rl):
        torch.testing.assert_close(b, a, atol=1e-5, rtol=1e-4)
    # and the flow is not trivially zero: the test compares networks that do something
    assert float(f_lr[0][:, 0].abs().mean()) > 0.1


def test_disp_from_flow_rejects_other_sizes():
    from udf_lib.models.pwc_disp import init_from_flow
    with pytest.raises(ValueError, match="differ in width"):
        init_from_flow(PWCDisp("tutorial"), PWCFlow("tutorial", width=0.5))


# ------------------------------------------------------------------ feature normalisation

def test_normalized_features_make_the_cost_volume_scale_free():
    """With normalize_features the cost volume of features scaled by k equals that of the
    features (without it, it scales by k^2), and the normalised maps' joint mean square is 1;
    a computation of the scale written out by hand agrees."""
    from udf_lib.models.cost_volume import cost_volume
    from udf_lib.models.pwc import normalized_features

    g = torch.Generator().manual_seed(4)
    f1, f2 = torch.randn(2, 2, 12, 8, 16, generator=g).unbind(0)
    f1 = f1 * torch.tensor([1.0, 5.0]).view(2, 1, 1, 1)     # two samples of different scale
    f2 = f2 * torch.tensor([1.0, 5.0]).view(2, 1, 1, 1)
    n1, n2 = normalized_features(f1, f2)
    for b in range(2):
        joint = torch.cat([f1[b].flatten(), f2[b].flatten()])
        torch.testing.assert_close(n1[b], f1[b] / joint.pow(2).mean().sqrt())
        assert float(torch.cat([n1[b].flatten(), n2[b].flatten()]).pow(2).mean()) == \
            pytest.approx(1.0, rel=1e-5)
    on = PWCFlow("tutorial", normalize_features=True).flow
    off = PWCFlow("tutorial").flow
    for k in (0.1, 7.0):
        torch.testing.assert_close(on._cost(k * f1, k * f2), on._cost(f1, f2), rtol=1e-4,
                                   atol=1e-5)
        torch.testing.assert_close(off._cost(k * f1, k * f2), k * k * off._cost(f1, f2),
                                   rtol=1e-4, atol=1e-5 * k * k)
    c1, c2 = (f - f.mean(dim=(2, 3), keepdim=True) for f in (f1, f2))   # the preset centres
    torch.testing.assert_close(on._cost(f1, f2), cost_volume(*normalized_features(c1, c2), 4, 4))


def test_normalize_features_reaches_each_pwc_network_and_old_checkpoints_stay_off():
    """``networks.flow.normalize_features`` and ``networks.disp.normalize_features`` build each
    PWC with it (the tutorial preset: both); a flat checkpoint config written before the field
    existed (no key) loads with it off in both, the way it was trained."""
    import json
    from pathlib import Path

    from udf_lib.models.networks import build_networks
    from udf_lib.train_config import TrainConfig, config_from_dict

    config = TrainConfig.preset("tutorial")
    nets = build_networks(config)
    assert nets.flow.config.normalize_features and nets.disp.config.normalize_features
    flow_only = build_networks(config.set("networks.disp.normalize_features", False))
    assert flow_only.flow.config.normalize_features
    assert not flow_only.disp.config.normalize_features
    fixture = Path(__file__).resolve().parents[1] / "fixtures" / "flat_checkpoint_configs.json"
    d = dict(json.loads(fixture.read_text())["stage1"])    # a flat config of an older export
    assert d.pop("normalize_features") is True
    assert config_from_dict({**d, "normalize_features": True}).networks.flow.normalize_features
    old = build_networks(config_from_dict(d))
    assert not old.flow.config.normalize_features and not old.disp.config.normalize_features
