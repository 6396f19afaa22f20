"""Networks and distributions of the learner (paper Sec. IV, appendices B-C)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

from dhal_jax import learner
from dhal_jax.config_utils import ConfigError
from dhal_jax.envs.types import ObsSpec
from dhal_jax.models.automaton import greedy_mode, mode_entropy, sample_mode, select_mode
from dhal_jax.models.distributions import ClippedGaussian, ScaledBeta
from dhal_jax.models.networks import DHALNetwork
from flax import linen as nn

from dhal_jax.models.vae import WindowConv, conv_output_length
from dhal_jax.training.update import mode_imbalance

SPEC = ObsSpec(history=20, frame=6, critic=7, dynamics=5, contacts=2, action=3)
H = 3.0


def _obs(key, lead):
    k1, k2 = jax.random.split(key)
    return {"actor": jax.random.normal(k1, lead + (SPEC.history, SPEC.frame)),
            "critic": jax.random.normal(k2, lead + (SPEC.critic,))}


@pytest.mark.parametrize("num_modes", [1, 3])
def test_act_shapes_and_ranges(num_modes):
    cfg = learner.small_config(num_modes=num_modes)
    ls = learner.init_learner(jax.random.key(0), SPEC, cfg)
    obs = _obs(jax.random.key(1), (2, 5))
    action, info = learner.act(ls.params, obs, jax.random.key(2), cfg)
    assert action.shape == (2, 5, SPEC.action)
    assert info["log_prob"].shape == (2, 5)
    assert info["values"].shape == (2, 5, 3)
    assert info["mode"].shape == (2, 5) and info["mode"].dtype == jnp.int32
    assert info["mode_probs"].shape == (2, 5, num_modes)
    assert info["latent"].shape == (2, 5, cfg.latent_dim)
    assert jnp.all(jnp.abs(action) <= H)
    assert jnp.all((info["mode"] >= 0) & (info["mode"] < num_modes))
    np.testing.assert_allclose(info["mode_probs"].sum(-1), 1.0, rtol=1e-5)
    # the latent is the selected mode's VAE mean
    mu, _ = learner.apply_network(ls.params, cfg, "encode", obs["actor"])
    np.testing.assert_allclose(info["latent"], select_mode(jax.nn.one_hot(info["mode"], num_modes), mu),
                               rtol=1e-5, atol=1e-6)
    det, det_info = learner.act(ls.params, obs, jax.random.key(3), cfg, deterministic=True)
    np.testing.assert_array_equal(det_info["mode"], jnp.argmax(det_info["mode_probs"], -1))
    dist = learner.apply_network(ls.params, cfg, "policy", obs["actor"], obs["critic"],
                          jax.nn.one_hot(det_info["mode"], num_modes))
    np.testing.assert_allclose(det, H * (2 * dist.alpha / (dist.alpha + dist.beta) - 1), rtol=1e-5, atol=1e-5)
    frame, contacts, mode = learner.predict_dynamics(ls.params, obs["actor"], cfg)
    assert frame.shape == (2, 5, SPEC.dynamics) and contacts.shape == (2, 5, SPEC.contacts)
    np.testing.assert_array_equal(mode, det_info["mode"])


def test_paper_sizes():
    """Appendix table: encoder flatten 3 x 10 = 30 for H = 20, latent 20, decoder 33 + 3, K = 3."""
    spec = ObsSpec(history=20, frame=48, critic=50, dynamics=33, contacts=3, action=12)
    cfg = learner.LearnerConfig()
    x = jnp.zeros((1, 20, 48))
    shapes = jax.eval_shape(DHALNetwork(spec, cfg).init, jax.random.key(0), x, jnp.zeros((1, 50)))["params"]
    assert conv_output_length(20, cfg.encoder_kernels, cfg.encoder_strides) == 3
    assert shapes["encoders"]["Dense_1"]["kernel"].shape == (3, 30, 64)
    assert shapes["encoders"]["mu"]["kernel"].shape == (3, 64, 20)
    assert shapes["selector"]["Dense_0"]["kernel"].shape == (960, 256)
    assert shapes["decoders"]["frame"]["kernel"].shape == (3, 256, 33)
    assert shapes["decoders"]["contact"]["kernel"].shape == (3, 256, 3)
    assert shapes["actor"]["MLP_0"]["Dense_0"]["kernel"].shape == (20 + 48, 512)
    assert shapes["actor"]["MLP_0"]["Dense_3"]["kernel"].shape == (128, 24)
    assert shapes["critics"]["Dense_0"]["kernel"].shape == (3, 50, 512)


@pytest.mark.parametrize("kernel,stride,length", [(6, 2, 20), (4, 2, 8), (3, 1, 5)])
def test_window_conv_is_nn_conv(kernel, stride, length):
    """The encoder's matmul convolution = flax's VALID nn.Conv: same parameters, same output."""
    x = jax.random.normal(jax.random.key(0), (2, 5, length, 7))
    ours = WindowConv(4, kernel, stride)
    ref = nn.Conv(4, kernel_size=(kernel,), strides=(stride,), padding="VALID")
    params = ref.init(jax.random.key(1), x)
    assert jax.tree.map(jnp.shape, ours.init(jax.random.key(1), x)) == jax.tree.map(jnp.shape, params)
    params = jax.tree.map(lambda p: jax.random.normal(jax.random.key(2), p.shape), params)  # non-zero bias
    out = ours.apply(params, x)
    assert out.shape == (2, 5, conv_output_length(length, (kernel,), (stride,)), 4)
    np.testing.assert_allclose(out, ref.apply(params, x), rtol=1e-5, atol=1e-5)


def test_encoder_conv_switch_keeps_params_and_values():
    """``encoder_conv=xla`` (nn.Conv, the speed baseline) runs the same parameters to the same mu."""
    cfg = learner.small_config()
    ls = learner.init_learner(jax.random.key(0), SPEC, cfg)
    history = _obs(jax.random.key(1), (4,))["actor"]
    mu, logvar = learner.apply_network(ls.params, cfg, "encode", history)
    xla = learner.small_config(encoder_conv="xla")
    mu_x, logvar_x = learner.apply_network(ls.params, xla, "encode", history)
    np.testing.assert_allclose(mu, mu_x, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(logvar, logvar_x, rtol=1e-5, atol=1e-6)
    with pytest.raises(ConfigError, match="encoder_conv"):
        learner.small_config(encoder_conv="cudnn")


def test_single_critic_values_and_privileged_actor():
    cfg = learner.small_config(critic="single_transfer", actor_input="privileged")
    ls = learner.init_learner(jax.random.key(0), SPEC, cfg)
    obs = _obs(jax.random.key(1), (4,))
    v = learner.values(ls.params, obs["critic"], cfg)
    assert v.shape == (4, 3)
    np.testing.assert_array_equal(v[:, 1:], 0.0)
    # the oracle actor ignores the history
    obs2 = {"actor": obs["actor"] + 1.0, "critic": obs["critic"]}
    a1, _ = learner.act(ls.params, obs, jax.random.key(2), cfg, deterministic=True)
    a2, _ = learner.act(ls.params, obs2, jax.random.key(2), cfg, deterministic=True)
    np.testing.assert_array_equal(a1, a2)


def test_config_validation():
    with pytest.raises(ConfigError, match="num_modes"):
        learner.LearnerConfig(num_modes=0)
    with pytest.raises(ConfigError, match="policy"):
        learner.LearnerConfig(policy="uniform")
    with pytest.raises(ConfigError, match="critic"):
        learner.LearnerConfig(critic="double")
    with pytest.raises(ConfigError, match="gamma"):
        learner.LearnerConfig(gamma=0.0)
    with pytest.raises(ConfigError, match="unknown LearnerConfig key"):
        learner.small_config(nonsense=1)
    with pytest.raises(ValueError, match="too short"):
        learner.init_learner(jax.random.key(0), ObsSpec(history=8, frame=6, critic=7), learner.small_config())


def test_straight_through_one_hot():
    logits = jnp.array([[0.3, -1.0, 2.0], [1.0, 1.0, 1.0]])
    w = jnp.array([0.5, -2.0, 1.5])
    for tau in (None, 0.5):
        onehot = sample_mode(logits, jax.random.key(0), tau)
        np.testing.assert_allclose(onehot.sum(-1), 1.0)
        assert set(np.unique(np.asarray(onehot))) <= {0.0, 1.0}
    grad_st = jax.grad(lambda l: jnp.sum(sample_mode(l, jax.random.key(0)) * w))(logits)
    grad_soft = jax.grad(lambda l: jnp.sum(jax.nn.softmax(l) * w))(logits)
    np.testing.assert_allclose(grad_st, grad_soft, rtol=1e-6)
    # the forward draw is Categorical(softmax(logits))
    draws = sample_mode(jnp.broadcast_to(logits[0], (20000, 3)), jax.random.key(1))
    np.testing.assert_allclose(draws.mean(0), jax.nn.softmax(logits[0]), atol=0.015)
    np.testing.assert_array_equal(greedy_mode(logits)[0], [0.0, 0.0, 1.0])
    np.testing.assert_allclose(mode_entropy(logits)[1], np.log(3.0), rtol=1e-6)


def _random_beta(key, shape=(64, 4)):
    k1, k2 = jax.random.split(key)
    out = jax.random.normal(k1, shape[:-1] + (2 * shape[-1],)) * 2.0
    return ScaledBeta.from_output(out, H), jax.random.uniform(k2, shape, minval=-H, maxval=H)


def test_beta_against_scipy():
    dist, action = _random_beta(jax.random.key(0))
    a, b = np.asarray(dist.alpha, np.float64), np.asarray(dist.beta, np.float64)
    assert np.all(a > 1.0) and np.all(b > 1.0)
    ref = scipy.stats.beta(a, b, loc=-H, scale=2 * H)
    np.testing.assert_allclose(dist.log_prob(action), ref.logpdf(np.asarray(action, np.float64)).sum(-1),
                               rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(dist.entropy(), ref.entropy().sum(-1), rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(dist.deterministic(), ref.mean(), rtol=1e-5, atol=1e-5)


def test_beta_sample_moments():
    dist = ScaledBeta(jnp.full((50000, 2), 2.5), jnp.full((50000, 2), 1.5), H)
    x = np.asarray(dist.sample(jax.random.key(0)))
    ref = scipy.stats.beta(2.5, 1.5, loc=-H, scale=2 * H)
    assert np.all(np.abs(x) <= H)
    np.testing.assert_allclose(x.mean(0), ref.mean(), atol=0.02)
    np.testing.assert_allclose(x.var(0), ref.var(), rtol=0.03)


def test_beta_finite_at_bounds():
    def logp(out, action):
        return ScaledBeta.from_output(out, H).log_prob(action).sum()

    out = jnp.array([[5.0, -5.0, 30.0, -30.0, 0.0, 30.0]])
    for edge in (H, -H):
        action = jnp.full((1, 3), edge)
        value, grad = jax.value_and_grad(logp)(out, action)
        assert np.isfinite(value) and np.all(np.isfinite(grad))


def test_gaussian_policy():
    dist = ClippedGaussian(jnp.array([[0.5, -2.0]]), jnp.log(jnp.array([[1.5, 2.0]])), H)
    raw = jnp.array([[4.5, -0.3]])   # one sample beyond the bound
    ref = scipy.stats.norm([0.5, -2.0], [1.5, 2.0])
    np.testing.assert_allclose(dist.log_prob(raw), ref.logpdf([4.5, -0.3]).sum(), rtol=1e-5)
    np.testing.assert_allclose(dist.entropy(), ref.entropy().sum(), rtol=1e-5)
    np.testing.assert_allclose(dist.env_action(raw), [[H, -0.3]], rtol=1e-6)
    cfg = learner.small_config(policy="gaussian", init_log_std=np.log(4.0))
    ls = learner.init_learner(jax.random.key(0), SPEC, cfg)
    action, info = learner.act(ls.params, _obs(jax.random.key(1), (256,)), jax.random.key(2), cfg)
    assert jnp.all(jnp.abs(action) <= H)
    assert jnp.any(jnp.abs(info["raw_action"]) > H)     # log-prob is of the unclipped sample
    np.testing.assert_array_equal(action, jnp.clip(info["raw_action"], -H, H))


def test_mode_imbalance():
    uniform = jnp.log(jnp.array([[0.9, 0.05, 0.05], [0.05, 0.9, 0.05], [0.05, 0.05, 0.9]]))
    np.testing.assert_allclose(mode_imbalance(uniform), 0.0, atol=1e-6)
    collapsed = jnp.log(jnp.array([[0.9, 0.05, 0.05]] * 3))
    assert mode_imbalance(collapsed) > 0.3
