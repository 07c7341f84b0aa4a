"""Tests for genhoi_core.diffusion (schedule, DDPM/DDIM samplers, sampling loop, EMA, loss).

Everything runs on CPU in a few seconds; all randomness is seeded.
"""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from genhoi_core.diffusion import (
    EMA,
    DDIMScheduler,
    DDIMStepOutput,
    DDPMScheduler,
    DDPMStepOutput,
    NoiseSchedule,
    SamplingCancelled,
    cosine_beta_schedule,
    diffusion_loss,
    sample,
)

T = 1000


@pytest.fixture(autouse=True)
def _one_thread():
    # Tiny tensors: thread start-up dominates and makes timings erratic on shared CPUs.
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def schedule() -> NoiseSchedule:
    return NoiseSchedule.cosine()


def _alpha_bar_eq17(t: int, s: float = 0.008) -> float:
    """Independent float64 evaluation of Nichol & Dhariwal eq. 17 for 0-based index t (= step t+1)."""
    f = lambda u: math.cos((u / T + s) / (1 + s) * math.pi / 2) ** 2  # noqa: E731
    return f(t + 1) / f(0)


# --------------------------------------------------------------------------- schedule


def test_cosine_beta_schedule_values():
    betas = cosine_beta_schedule()
    assert betas.dtype == torch.float64 and betas.shape == (T,)
    assert bool((betas > 0).all()) and bool((betas <= 0.999).all())
    assert betas[-1].item() == pytest.approx(0.999)  # clipped at t = T
    assert bool((betas[1:] >= betas[:-1]).all()), "cosine betas increase monotonically"
    ac = torch.cumprod(1 - betas, 0)
    assert bool((ac[1:] < ac[:-1]).all())
    assert ac[0].item() == pytest.approx(1 - betas[0].item(), abs=1e-12)
    assert ac[-1].item() < 1e-6
    for t in (0, 1, 100, 250, 500, 750, 900):  # before any clipping
        assert ac[t].item() == pytest.approx(_alpha_bar_eq17(t), rel=1e-9)
    assert ac[499].item() == pytest.approx(0.5, abs=0.02)  # the cosine schedule's midpoint
    # s and max_beta are honoured
    assert cosine_beta_schedule(10, max_beta=0.5).max().item() == pytest.approx(0.5)
    assert not torch.allclose(cosine_beta_schedule(10, s=0.0), cosine_beta_schedule(10))


def test_noise_schedule_fields(schedule):
    s = schedule
    assert s.num_timesteps == T
    for name in ("betas", "alphas_cumprod", "posterior_variance", "posterior_mean_coef1"):
        assert getattr(s, name).dtype == torch.float32
    assert s.alphas_cumprod_prev[0].item() == 1.0
    assert torch.allclose(s.alphas_cumprod_prev[1:], s.alphas_cumprod[:-1])
    assert s.posterior_variance[0].item() == 0.0
    assert s.posterior_log_variance_clipped[0].item() == pytest.approx(math.log(s.posterior_variance[1].item()))
    assert bool(torch.isfinite(s.posterior_log_variance_clipped).all())
    t = 300
    ab, ab_prev, b = _alpha_bar_eq17(t), _alpha_bar_eq17(t - 1), s.betas[t].item()
    assert s.posterior_variance[t].item() == pytest.approx((1 - ab_prev) / (1 - ab) * b, rel=1e-5)
    assert s.posterior_mean_coef1[t].item() == pytest.approx(math.sqrt(ab_prev) * b / (1 - ab), rel=1e-5)
    assert s.posterior_mean_coef2[t].item() == pytest.approx(math.sqrt(1 - b) * (1 - ab_prev) / (1 - ab), rel=1e-5)
    moved = s.to("meta")
    assert moved.betas.device.type == "meta" and moved.num_timesteps == T
    assert s.betas.device.type == "cpu"  # .to() returns a copy


def test_q_sample_statistics(schedule):
    g = torch.Generator().manual_seed(0)
    x0 = torch.full((200_000, 1), 2.0)
    for t in (0, 250, 500, 999):
        xt = schedule.q_sample(x0, t, generator=g)
        ab = _alpha_bar_eq17(t)
        assert xt.mean().item() == pytest.approx(2.0 * math.sqrt(ab), abs=0.01)
        assert xt.std().item() == pytest.approx(math.sqrt(1 - ab), abs=0.01)
    # per-sample t and explicit noise
    x0 = torch.randn(4, 5, 3, generator=g)
    noise = torch.randn(4, 5, 3, generator=g)
    t = torch.tensor([0, 10, 500, 999])
    xt = schedule.q_sample(x0, t, noise)
    for i in range(4):
        ab = schedule.alphas_cumprod[t[i]]
        assert torch.allclose(xt[i], ab.sqrt() * x0[i] + (1 - ab).sqrt() * noise[i], atol=1e-6)
    # eps recovered from x0 (used by DDIM)
    assert torch.allclose(schedule.predict_eps_from_x0(xt, t, x0)[1:], noise[1:], atol=1e-3)
    with pytest.raises(ValueError, match=r"\[0, 1000\)"):
        schedule.q_sample(x0, 1000)


def test_posterior_mean_variance(schedule):
    g = torch.Generator().manual_seed(1)
    x0, xt = torch.randn(3, 7, generator=g), torch.randn(3, 7, generator=g)
    mean, var, log_var = schedule.posterior_mean_variance(x0, xt, 0)
    assert torch.allclose(mean, x0, atol=1e-5)  # q(x_{-1} | x_0, x_0) is the data itself
    assert var.abs().max().item() == 0.0
    mean, var, log_var = schedule.posterior_mean_variance(x0, xt, torch.tensor([1, 400, 999]))
    assert mean.shape == (3, 7) and var.shape == (3, 1)
    assert torch.allclose(log_var.exp(), var, rtol=1e-5)
    ab, ab_prev = _alpha_bar_eq17(400), _alpha_bar_eq17(399)
    b = 1 - ab / ab_prev
    expect = math.sqrt(ab_prev) * b / (1 - ab) * x0[1] + math.sqrt(1 - b) * (1 - ab_prev) / (1 - ab) * xt[1]
    assert torch.allclose(mean[1], expect, atol=1e-5)


# ------------------------------------------------------------------------- schedulers


def test_timesteps(schedule):
    ddpm = DDPMScheduler(schedule=schedule)
    assert ddpm.timesteps.tolist() == list(range(T - 1, -1, -1))
    d50 = DDIMScheduler(schedule=schedule, num_inference_steps=50)
    assert len(d50.timesteps) == 50 and d50.timesteps[0] == 980 and d50.timesteps[-1] == 0
    assert bool((d50.timesteps[:-1] - d50.timesteps[1:] == 20).all())
    d10 = DDIMScheduler(schedule=schedule, num_inference_steps=10)
    assert d10.timesteps.tolist() == [900, 800, 700, 600, 500, 400, 300, 200, 100, 0]
    d30 = DDIMScheduler(schedule=schedule, num_inference_steps=30)  # 1000 % 30 != 0
    assert len(d30.timesteps) == 30 and d30.timesteps[0] == 29 * 33 and d30.timesteps[-1] == 0
    with pytest.raises(ValueError, match="num_inference_steps"):
        DDIMScheduler(schedule=schedule, num_inference_steps=0)
    with pytest.raises(ValueError, match="eta"):
        DDIMScheduler(schedule=schedule, eta=-1.0)


def test_step_outputs(schedule):
    x = torch.randn(2, 3, generator=torch.Generator().manual_seed(0))
    out = DDPMScheduler(schedule=schedule, clip_sample=1.0).step(3 * torch.ones(2, 3), 500, x)
    assert isinstance(out, DDPMStepOutput) and torch.equal(out.pred_original_sample, torch.ones(2, 3))
    # t = 0: no noise, the sample is the (clipped) x0 prediction
    out0 = DDPMScheduler(schedule=schedule).step(torch.full((2, 3), 0.7), 0, x)
    assert torch.allclose(out0.prev_sample, torch.full((2, 3), 0.7), atol=1e-5)
    outi = DDIMScheduler(schedule=schedule, eta=1.0).step(torch.full((2, 3), 0.7), 0, x)
    assert isinstance(outi, DDIMStepOutput) and torch.allclose(outi.prev_sample, torch.full((2, 3), 0.7))


@pytest.mark.parametrize(
    "make",
    [
        lambda s: DDPMScheduler(schedule=s),
        lambda s: DDIMScheduler(schedule=s, num_inference_steps=50),
        lambda s: DDIMScheduler(schedule=s, num_inference_steps=50, eta=1.0),
    ],
    ids=["ddpm1000", "ddim50", "ddim50_eta1"],
)
def test_oracle_denoiser_reaches_target(schedule, make):
    target = torch.tensor([[0.3, -1.2, 2.0, 0.0]]).repeat(5, 1)
    out = sample(lambda x, t: target, make(schedule), (5, 4), generator=torch.Generator().manual_seed(0))
    assert out.shape == (5, 4)
    assert (out - target).abs().max().item() < 1e-3


@pytest.mark.parametrize("kind", ["ddpm", "ddim_eta0", "ddim_eta1"])
def test_reverse_marginals_match_forward_process(schedule, kind):
    """With the exact x0, every sampler's x_t is distributed as q(x_t | x0) (DDPM eq. 4; DDIM Sec. 4.1)."""
    if kind == "ddpm":
        sch = DDPMScheduler(schedule=schedule)
    else:
        sch = DDIMScheduler(schedule=schedule, num_inference_steps=50, eta=0.0 if kind == "ddim_eta0" else 1.0)
    g = torch.Generator().manual_seed(3)
    x0 = torch.full((20_000, 1), 1.5)
    x = torch.randn(x0.shape, generator=g)
    stop = 500
    for t in sch.timesteps.tolist():
        if t <= stop:
            break
        x = sch.step(x0, t, x, generator=g).prev_sample
    ab = schedule.alphas_cumprod[stop].item()
    assert x.mean().item() == pytest.approx(1.5 * math.sqrt(ab), abs=0.03)
    assert x.std().item() == pytest.approx(math.sqrt(1 - ab), abs=0.03)


def test_ddim_eta1_full_length_equals_ddpm(schedule):
    """DDIM with eta = 1 on all 1000 steps is the DDPM ancestral sampler (DDIM eq. 16 gives sigma^2 = beta-tilde)."""

    def fn(x, t):
        return torch.tanh(x) * 0.8 + 0.1 * (t.float()[:, None] / T)

    x_T = torch.randn(6, 2, generator=torch.Generator().manual_seed(5))
    a = sample(fn, DDPMScheduler(schedule=schedule), None, x_T=x_T, generator=torch.Generator().manual_seed(9))
    b = sample(
        fn,
        DDIMScheduler(schedule=schedule, num_inference_steps=T, eta=1.0),
        None,
        x_T=x_T,
        generator=torch.Generator().manual_seed(9),
    )
    assert torch.allclose(a, b, atol=1e-4)


def test_ddim_eta0_is_deterministic(schedule):
    def fn(x, t):
        return torch.sin(x) + 0.01 * t.float()[:, None]

    x_T = torch.randn(4, 3, generator=torch.Generator().manual_seed(0))
    sch = DDIMScheduler(schedule=schedule, num_inference_steps=20)
    a = sample(fn, sch, (4, 3), x_T=x_T, generator=torch.Generator().manual_seed(1))
    b = sample(fn, sch, (4, 3), x_T=x_T.clone(), generator=torch.Generator().manual_seed(2))
    assert torch.equal(a, b)
    assert torch.equal(x_T, torch.randn(4, 3, generator=torch.Generator().manual_seed(0)))  # x_T untouched
    noisy = DDIMScheduler(schedule=schedule, num_inference_steps=20, eta=0.5)
    c = sample(fn, noisy, None, x_T=x_T, generator=torch.Generator().manual_seed(1))
    d = sample(fn, noisy, None, x_T=x_T, generator=torch.Generator().manual_seed(1))
    e = sample(fn, noisy, None, x_T=x_T, generator=torch.Generator().manual_seed(2))
    assert torch.equal(c, d) and not torch.allclose(c, e)


# ---------------------------------------------------------------- guidance / callback


def test_guidance_applied_only_in_last_steps(schedule):
    calls = []
    target, guided = torch.zeros(2, 3), torch.full((2, 3), 0.25)

    def guidance(x0, t):
        assert torch.is_grad_enabled()  # guidance takes gradients even under no_grad
        x0 = x0.clone().requires_grad_(True)
        loss = ((x0 - guided) ** 2).sum()
        (grad,) = torch.autograd.grad(loss, x0)
        calls.append(t)
        return x0 - 0.5 * grad  # one exact Newton step onto `guided`

    sch = DDIMScheduler(schedule=schedule, num_inference_steps=50)
    with torch.no_grad():
        out = sample(lambda x, t: target, sch, (2, 3), guidance_fn=guidance, guidance_last_steps=10)
    assert calls == sch.timesteps[-10:].tolist() == [180, 160, 140, 120, 100, 80, 60, 40, 20, 0]
    assert torch.allclose(out, guided, atol=1e-5)  # the adjusted x0 is what the scheduler used

    calls.clear()
    sample(lambda x, t: target, DDPMScheduler(schedule=schedule), (2, 3), guidance_fn=guidance, guidance_last_steps=7)
    assert calls == [6, 5, 4, 3, 2, 1, 0]
    calls.clear()
    out = sample(lambda x, t: target, sch, (2, 3), guidance_fn=guidance, guidance_last_steps=0)
    assert calls == [] and torch.allclose(out, target, atol=1e-5)


def test_callback_progress_and_cancellation(schedule):
    sch = DDIMScheduler(schedule=schedule, num_inference_steps=10)
    seen, n_denoise = [], [0]

    def fn(x, t):
        n_denoise[0] += 1
        assert t.dtype == torch.long and t.shape == (x.shape[0],)
        return torch.zeros_like(x)

    sample(fn, sch, (1, 2), callback=lambda i, n, t: seen.append((i, n, t)))  # None -> continue
    assert seen == [(i, 10, 900 - 100 * i) for i in range(10)] and n_denoise[0] == 10

    n_denoise[0] = 0
    with pytest.raises(SamplingCancelled):
        sample(fn, sch, (1, 2), callback=lambda i, n, t: i < 3)
    assert n_denoise[0] == 3

    def raising(i, n, t):
        if i == 5:
            raise SamplingCancelled("user pressed stop")

    n_denoise[0] = 0
    with pytest.raises(SamplingCancelled, match="user pressed stop"):
        sample(fn, sch, (1, 2), callback=raising)
    assert n_denoise[0] == 5


# -------------------------------------------------------------------------- training


def test_diffusion_loss(schedule):
    g = torch.Generator().manual_seed(0)
    x0 = torch.randn(4, 6, 3, generator=g)
    assert diffusion_loss(lambda xt, t: x0, x0, schedule).item() == 0.0
    off = lambda xt, t: x0 + 0.5  # noqa: E731
    assert diffusion_loss(off, x0, schedule).item() == pytest.approx(0.5)
    assert diffusion_loss(off, x0, schedule, loss="l2").item() == pytest.approx(0.25)
    # per-frame mask: the error is only on masked-out frames -> zero loss
    frame_mask = torch.ones(4, 6)
    frame_mask[:, 4:] = 0
    bad_tail = lambda xt, t: x0 + (torch.arange(6) >= 4).float()[None, :, None] * 3.0  # noqa: E731
    assert diffusion_loss(bad_tail, x0, schedule, mask=frame_mask).item() == 0.0
    assert diffusion_loss(bad_tail, x0, schedule, mask=frame_mask.bool()).item() == 0.0
    assert diffusion_loss(bad_tail, x0, schedule).item() == pytest.approx(1.0)  # 3.0 on 2 of 6 frames
    # the masked loss is the mean over the kept elements only (not diluted by the masked-out ones)
    assert diffusion_loss(off, x0, schedule, mask=frame_mask).item() == pytest.approx(0.5)
    half = torch.tensor([1.0, 1.0, 0.0, 0.0, 0.0, 0.0]).expand(4, 6)
    assert diffusion_loss(bad_tail, x0, schedule, mask=1 - half).item() == pytest.approx(1.5)  # 3.0 on 2 of 4
    # per-feature mask
    feat_mask = torch.tensor([1.0, 0.0, 0.0]).reshape(1, 1, 3)
    bad_feat = lambda xt, t: x0 + torch.tensor([0.0, 2.0, 2.0])  # noqa: E731
    assert diffusion_loss(bad_feat, x0, schedule, mask=feat_mask).item() == 0.0
    # t and noise come from the generator; t is a long (B,) tensor; x_t is q_sample
    seen = {}

    def record(xt, t):
        seen.setdefault("t", []).append(t)
        seen.setdefault("xt", []).append(xt)
        return xt

    l1 = diffusion_loss(record, x0, schedule, generator=torch.Generator().manual_seed(7))
    l2 = diffusion_loss(record, x0, schedule, generator=torch.Generator().manual_seed(7))
    assert l1.item() == l2.item() and torch.equal(seen["t"][0], seen["t"][1])
    assert seen["t"][0].dtype == torch.long and seen["t"][0].shape == (4,)
    big = diffusion_loss(record, torch.zeros(4096, 1), schedule, generator=torch.Generator().manual_seed(8))
    t_big = seen["t"][-1]
    assert 0 <= t_big.min() and t_big.max() < T and abs(t_big.float().mean().item() - 499.5) < 20
    assert big.item() > 0
    with pytest.raises(ValueError, match="'l1', 'l2'"):
        diffusion_loss(off, x0, schedule, loss="huber")


class _ToyDenoiser(nn.Module):
    def __init__(self, hidden: int = 64) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(2 + 8, hidden), nn.SiLU(), nn.Linear(hidden, hidden), nn.SiLU(), nn.Linear(hidden, 2))

    def forward(self, x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        f = t.float()[:, None] / T * torch.arange(1, 5).float()[None] * math.pi
        return self.net(torch.cat([x, torch.sin(f), torch.cos(f)], -1))


MODES = torch.tensor([[1.0, 1.0], [-1.0, -1.0]])


def _mode_stats(points: torch.Tensor) -> tuple[float, float]:
    d = torch.cdist(points, MODES)
    near = (d.min(1).values < 0.2).float().mean().item()
    frac_mode0 = (d.argmin(1) == 0).float().mean().item()
    return near, frac_mode0


def test_toy_two_mode_training(schedule):
    torch.manual_seed(0)
    model = _ToyDenoiser()
    ema = EMA(model, decay=0.9, update_after_step=100, update_every=1)
    untrained = _ToyDenoiser()
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    g = torch.Generator().manual_seed(0)
    for _ in range(200):
        x0 = MODES[torch.randint(0, 2, (256,), generator=g)]
        loss = diffusion_loss(model, x0, schedule, generator=g)
        opt.zero_grad()
        loss.backward()
        opt.step()
        ema.update()
    ddim, ddpm = DDIMScheduler(schedule=schedule, num_inference_steps=50), DDPMScheduler(schedule=schedule)
    for name, net, sch in (("model", model, ddim), ("model", model, ddpm), ("ema", ema.ema_model, ddim)):
        with torch.no_grad():
            pts = sample(net, sch, (512, 2), generator=torch.Generator().manual_seed(1))
        near, frac0 = _mode_stats(pts)
        assert near > 0.8, f"{name}/{type(sch).__name__}: only {near:.2f} of samples near a mode"
        assert 0.3 < frac0 < 0.7, f"{name}/{type(sch).__name__}: mode balance {frac0:.2f}"
    # the criterion discriminates: an untrained network fails it
    pts = sample(untrained, DDIMScheduler(schedule=schedule), (512, 2), generator=torch.Generator().manual_seed(1))
    near, frac0 = _mode_stats(pts)
    assert near < 0.5 or not 0.3 < frac0 < 0.7


# ------------------------------------------------------------------------------- EMA


def test_ema_math():
    model = nn.Linear(1, 1, bias=False)
    with torch.no_grad():
        model.weight.fill_(1.0)
    ema = EMA(model, decay=0.5, update_after_step=0, update_every=1)
    assert not any(p.requires_grad for p in ema.ema_model.parameters())
    assert ema.ema_model is not model and not ema.ema_model.training
    with torch.no_grad():
        model.weight.fill_(3.0)
    ema.update()
    assert ema.ema_model.weight.item() == pytest.approx(2.0)  # 0.5 * 1 + 0.5 * 3
    ema.update()
    assert ema.ema_model.weight.item() == pytest.approx(2.5)
    assert model.weight.item() == 3.0 and model.weight.requires_grad

    state = ema.state_dict()
    other = EMA(nn.Linear(1, 1, bias=False), decay=0.5)
    other.load_state_dict(state)
    assert other.ema_model.weight.item() == pytest.approx(2.5) and other.step == 2
    assert other.update_after_step == 0 and other.update_every == 1

    # an asymmetric decay: ema <- 0.75 * ema + 0.25 * model
    ema75 = EMA(nn.Linear(1, 1, bias=False), decay=0.75, update_after_step=0, update_every=1)
    with torch.no_grad():
        ema75.ema_model.weight.fill_(1.0)
        ema75.model.weight.fill_(3.0)
    ema75.update()
    assert ema75.ema_model.weight.item() == pytest.approx(1.5)

    # warm-up copies, update_every skips
    with torch.no_grad():
        model.weight.fill_(0.0)
    ema2 = EMA(model, decay=0.5, update_after_step=2, update_every=2)
    with torch.no_grad():
        model.weight.fill_(4.0)
    ema2.update()  # step 1: not due
    assert ema2.ema_model.weight.item() == 0.0
    ema2.update()  # step 2: <= update_after_step -> copy
    assert ema2.ema_model.weight.item() == 4.0
    with torch.no_grad():
        model.weight.fill_(8.0)
    ema2.update()  # step 3: not due
    assert ema2.ema_model.weight.item() == 4.0
    ema2.update()  # step 4: average
    assert ema2.ema_model.weight.item() == pytest.approx(6.0)
    # defaults follow CHOIS
    assert EMA(model).decay == 0.995


# ------------------------------------------------------------------------ regression


_W = (torch.arange(9, dtype=torch.float32).reshape(3, 3) - 4.0) / 8.0
_B = torch.tensor([0.1, -0.2, 0.3])


def _fixed_denoiser(x, t):
    return torch.tanh(x @ _W + _B) * (1.0 - t.float()[:, None] / 2000.0) + 0.5


@pytest.mark.parametrize(
    "kind, expected_mean",
    [("ddim50", 0.7409033179283142), ("ddim50_eta05", 0.7405967712402344), ("ddpm1000", 0.7524825930595398)],
)
def test_regression_seeded_sample(schedule, kind, expected_mean):
    """Recorded once from this implementation (torch 2.13 CPU); guards against silent numeric changes."""
    sch = {
        "ddim50": lambda: DDIMScheduler(schedule=schedule),
        "ddim50_eta05": lambda: DDIMScheduler(schedule=schedule, eta=0.5),
        "ddpm1000": lambda: DDPMScheduler(schedule=schedule),
    }[kind]()
    out = sample(_fixed_denoiser, sch, (8, 3), generator=torch.Generator().manual_seed(1234))
    assert out.mean().item() == pytest.approx(expected_mean, abs=1e-4)
