import dataclasses

import pytest
import torch

from genhoi_core.errors import GenHOIError
from genhoi_core.nn.pointnet2 import (
    PAPER_MSG,
    SMALL_MSG,
    MSGLayerSpec,
    PointNet2Config,
    PointNet2Encoder,
    SetAbstraction,
    SetAbstractionMSG,
)

# A tiny config for fast structural tests (same shape of layers as the named ones).
TINY = PointNet2Config(
    sa_layers=(
        MSGLayerSpec(num_centroids=16, radii=(0.2, 0.4), num_samples=(4, 8), mlps=((8, 8), (8, 16))),
        MSGLayerSpec(num_centroids=8, radii=(0.4, 0.8), num_samples=(4, 8), mlps=((16,), (16, 16))),
    ),
    global_mlp=(32,),
    name="tiny",
)


def _inputs(batch=2, n=128, channels=4, seed=0):
    gen = torch.Generator().manual_seed(seed)
    xyz = torch.rand(batch, n, 3, generator=gen) - 0.5  # a 1 m cube around the origin
    features = torch.randn(batch, n, channels, generator=gen) if channels else None
    return xyz, features


def test_set_abstraction_shapes():
    torch.manual_seed(0)
    xyz, feats = _inputs(2, 128, 4)
    sa = SetAbstraction(num_centroids=32, radius=0.2, num_samples=8, in_channels=4, mlp=(16, 32))
    new_xyz, new_feats = sa(xyz, feats)
    assert new_xyz.shape == (2, 32, 3)
    assert new_feats.shape == (2, 32, 32)
    assert sa.out_channels == 32
    # Centroids are input points (FPS from index 0).
    assert torch.equal(new_xyz[:, 0], xyz[:, 0])
    # Without features: only relative xyz goes in.
    sa0 = SetAbstraction(num_centroids=10, radius=0.3, num_samples=4, in_channels=0, mlp=(8,))
    assert sa0(xyz)[1].shape == (2, 10, 8)


def test_group_all_shapes_and_permutation_invariance():
    torch.manual_seed(0)
    xyz, feats = _inputs(3, 64, 5, seed=1)
    sa = SetAbstraction(in_channels=5, mlp=(16, 24), group_all=True)
    new_xyz, out = sa(xyz, feats)
    assert new_xyz.shape == (3, 1, 3) and float(new_xyz.abs().max()) == 0.0
    assert out.shape == (3, 1, 24)
    perm = torch.randperm(64, generator=torch.Generator().manual_seed(2))
    _, out_perm = sa(xyz[:, perm], feats[:, perm])
    assert torch.allclose(out, out_perm, atol=1e-5)


def test_msg_shapes():
    torch.manual_seed(0)
    xyz, feats = _inputs(2, 200, 1)
    sa = SetAbstractionMSG(
        num_centroids=50, radii=(0.1, 0.2, 0.4), num_samples=(4, 8, 16), in_channels=1, mlps=((8, 16), (16, 32), (8,))
    )
    new_xyz, new_feats = sa(xyz, feats)
    assert new_xyz.shape == (2, 50, 3)
    assert new_feats.shape == (2, 50, 16 + 32 + 8)
    assert sa.out_channels == 56


def test_paper_msg_encoder_shapes_and_levels():
    torch.manual_seed(0)
    enc = PointNet2Encoder(in_channels=1, out_dim=512, config=PAPER_MSG)
    xyz, feats = _inputs(1, 300, 1)  # batch size 1 is fine with GroupNorm
    out, levels = enc(xyz, feats, return_centroids=True)
    assert out.shape == (1, 512)
    assert [tuple(x.shape) for x, _ in levels] == [(1, 256, 3), (1, 128, 3)]
    assert [tuple(f.shape) for _, f in levels] == [(1, 256, 64 + 128), (1, 128, 128 + 256 + 256)]
    assert enc(xyz, feats).shape == (1, 512)


def test_named_configs_match_the_paper_and_small_is_cheaper():
    sa1, sa2 = PAPER_MSG.sa_layers
    assert (sa1.num_centroids, sa1.radii, sa1.num_samples) == (256, (0.1, 0.2), (16, 32))
    assert sa1.mlps == ((32, 32, 64), (64, 64, 128))
    assert (sa2.num_centroids, sa2.radii, sa2.num_samples) == (128, (0.2, 0.4, 0.8), (16, 32, 64))
    assert sa2.mlps == ((64, 64, 128), (128, 128, 256), (128, 128, 256))
    assert PAPER_MSG.global_mlp == (256, 512)
    small1, small2 = SMALL_MSG.sa_layers
    assert (small1.num_centroids, small2.num_centroids) == (64, 32)
    assert (small1.radii, small2.radii) == (sa1.radii, sa2.radii)
    paper = sum(p.numel() for p in PointNet2Encoder(in_channels=1, config=PAPER_MSG).parameters())
    small = sum(p.numel() for p in PointNet2Encoder(in_channels=1, config=SMALL_MSG).parameters())
    assert small < paper / 2


def test_small_msg_encoder_contact_encoder_input():
    torch.manual_seed(0)
    # Contact-aware encoder input: 500 object + 1000 human points with a one-hot channel.
    enc = PointNet2Encoder(in_channels=1, out_dim=256, config=SMALL_MSG)
    gen = torch.Generator().manual_seed(3)
    xyz = torch.randn(2, 1500, 3, generator=gen) * 0.3
    onehot = torch.cat([torch.zeros(2, 500, 1), torch.ones(2, 1000, 1)], dim=1)
    out = enc(xyz, onehot)
    assert out.shape == (2, 256)
    assert torch.isfinite(out).all()


def test_encoder_gradients_reach_inputs_and_all_parameters():
    torch.manual_seed(0)
    enc = PointNet2Encoder(in_channels=4, out_dim=32, config=TINY)
    xyz, feats = _inputs(2, 64, 4, seed=4)
    xyz.requires_grad_(True)
    feats.requires_grad_(True)
    out = enc(xyz, feats)
    (out * torch.randn_like(out)).sum().backward()
    for name, tensor in (("xyz", xyz), ("features", feats)):
        assert tensor.grad is not None and torch.isfinite(tensor.grad).all(), name
        assert float(tensor.grad.abs().sum()) > 0, name
    for name, p in enc.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert float(p.grad.abs().sum()) > 0, name


def test_encoder_is_deterministic_batch_independent_and_fps_order_robust():
    torch.manual_seed(0)
    enc = PointNet2Encoder(in_channels=4, out_dim=32, config=TINY)
    xyz, feats = _inputs(3, 96, 4, seed=5)
    out, levels = enc(xyz, feats, return_centroids=True)
    assert torch.equal(out, enc(xyz, feats))
    # GroupNorm: a sample's feature does not depend on the rest of its batch.
    assert torch.allclose(enc(xyz[1:2], feats[1:2]), out[1:2], atol=1e-5)
    # Permuting points (keeping the FPS start, index 0) gives the same centroids.
    perm = torch.cat([torch.zeros(1, dtype=torch.long), 1 + torch.randperm(95, generator=torch.Generator().manual_seed(6))])
    _, levels_perm = enc(xyz[:, perm], feats[:, perm], return_centroids=True)
    for (c, _), (c_perm, _) in zip(levels[:1], levels_perm[:1]):
        key = lambda t: t[torch.argsort(t[:, 0])]  # noqa: E731
        for b in range(3):
            assert torch.equal(key(c[b]), key(c_perm[b]))


def test_batchnorm_and_no_norm_options():
    torch.manual_seed(0)
    xyz, feats = _inputs(2, 64, 4, seed=7)
    for norm in ("batch", "none"):
        cfg = dataclasses.replace(TINY, norm=norm)
        enc = PointNet2Encoder(in_channels=4, out_dim=16, config=cfg)
        assert enc(xyz, feats).shape == (2, 16)
        enc.eval()
        assert enc(xyz[:1], feats[:1]).shape == (1, 16)
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in PointNet2Encoder(
        in_channels=4, config=dataclasses.replace(TINY, norm="batch")).modules())
    assert any(isinstance(m, torch.nn.GroupNorm) for m in PointNet2Encoder(in_channels=4, config=TINY).modules())


def test_validation_errors_name_the_options():
    enc = PointNet2Encoder(in_channels=4, out_dim=16, config=TINY)
    xyz, feats = _inputs(1, 64, 4)
    with pytest.raises(GenHOIError, match=r"N>=16"):
        enc(xyz[:, :10], feats[:, :10])
    with pytest.raises(GenHOIError, match=r"C=4"):
        enc(xyz, feats[..., :3])
    with pytest.raises(GenHOIError, match="required"):
        enc(xyz, None)
    with pytest.raises(GenHOIError, match=r"\[B, N, 3\]"):
        enc(xyz[..., :2], feats)
    with pytest.raises(GenHOIError, match="'group', 'batch', 'none'"):
        dataclasses.replace(TINY, norm="layer")
    with pytest.raises(GenHOIError, match="at most as many centroids"):
        PointNet2Config(sa_layers=(TINY.sa_layers[1], TINY.sa_layers[0]))
    with pytest.raises(GenHOIError, match="same length"):
        SetAbstractionMSG(num_centroids=4, radii=(0.1, 0.2), num_samples=(4,), in_channels=0, mlps=((8,), (8,)))
    with pytest.raises(GenHOIError, match="group_all"):
        SetAbstraction(in_channels=0, mlp=(8,))
    with pytest.raises(GenHOIError, match="PAPER_MSG or SMALL_MSG"):
        PointNet2Encoder(in_channels=1, config="paper")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA is not available on this machine")
def test_encoder_runs_on_cuda_and_matches_cpu():
    from genhoi_core.geometry.pointops import ball_query, farthest_point_sample, knn

    torch.manual_seed(0)
    enc = PointNet2Encoder(in_channels=1, out_dim=64, config=SMALL_MSG)
    xyz, feats = _inputs(2, 1500, 1, seed=8)
    ref = enc(xyz, feats)
    fps_ref = farthest_point_sample(xyz, 64)
    xyz_c = xyz.cuda()
    assert torch.equal(farthest_point_sample(xyz_c, 64).cpu(), fps_ref)
    assert torch.equal(knn(xyz_c[:, :100], xyz_c, 8)[1].cpu(), knn(xyz[:, :100], xyz, 8)[1])
    assert torch.equal(
        ball_query(xyz_c, xyz_c[:, :50], radius=0.1, num_samples=16).cpu(),
        ball_query(xyz, xyz[:, :50], radius=0.1, num_samples=16),
    )
    tf32 = torch.backends.cudnn.allow_tf32
    torch.backends.cudnn.allow_tf32 = False  # compare in full float32
    try:
        enc_cuda = enc.to("cuda")
        out = enc_cuda(xyz_c, feats.cuda())
    finally:
        torch.backends.cudnn.allow_tf32 = tf32
    assert out.device.type == "cuda"
    torch.testing.assert_close(out.cpu(), ref, atol=1e-4, rtol=1e-4)
