"""The MAML meta-gradient: a hand-derived quadratic, finite differences on a tiny world
(float64), first order vs second order, and the score-function correction.

The float64 checks run in a subprocess with JAX_ENABLE_X64=1 (x64 is process-global):
this file re-runs itself there with ``-k x64``.
"""

from __future__ import annotations

import os
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from _subproc import run_pytest
from uavmeta.meta.maml import adapted_objective, inner_update, meta_objective, meta_update

X64 = bool(jax.config.read("jax_enable_x64"))
only_f32 = pytest.mark.skipif(X64, reason="runs in the default (x32) process")
only_x64 = pytest.mark.skipif(not X64, reason="runs in the JAX_ENABLE_X64=1 subprocess")

TINY = [
    "world.n_drones=2",
    "world.n_clusters=3",
    "world.users_per_cluster=4",
    "world.max_steps=3",
    "world.area_radius=3000.0",
    "network.actor_hidden=[8]",
    "network.critic_hidden=[8]",
    "train.episodes_per_iteration=2",
]
# A VD-RL critic loss that is a genuine function of the critic (its regression target is
# data, not a held-constant function of the critic), so that finite differences of its
# value measure the meta-gradient's critic block.
GENUINE_CRITIC = ["algo.lam=1.0"]  # gamma 1: the lambda-return is the Monte Carlo return


def _layout_and_task(cfg, key):
    """The run's layout and its first training task of meta-iteration 0, sampled by one
    jitted program (as the samplers of `uavmeta.meta.tasks` run them): sampled eagerly,
    op by op, their ops took longer to compile than the whole program."""
    from uavmeta.meta.tasks import run_layout, training_tasks

    @jax.jit
    def sample(key_data):
        k = jax.random.wrap_key_data(key_data)
        layout = run_layout(k, cfg)
        return layout, jax.tree.map(lambda x: x[0], training_tasks(k, layout, cfg, 0, 1))

    return sample(jax.random.key_data(key))


# ------------------------------------------------------------------ quadratic toy task


def _quadratic_loss(params, task):
    # L(theta; task) = 1/2 sum_i h_i (theta_i - t_i)^2, curvatures h_a = (2, 1), h_c = 4.
    la = 0.5 * jnp.sum(jnp.array([2.0, 1.0]) * (params["actor"] - task["a"]) ** 2)
    lc = 0.5 * jnp.sum(4.0 * (params["critic"] - task["c"]) ** 2)
    return la + lc, {"critic_loss": lc, "actor_loss": la}


_QUAD = {
    "loss_fn": _quadratic_loss,
    "sample_fn": lambda params, task, key: (task, jnp.zeros(())),  # the "experience" is the task
    "logp_fn": lambda params, exp: jnp.zeros(()),
    "alpha_a": 0.1,
    "alpha_c": 0.05,
}
_THETA = {"actor": jnp.array([1.0, -2.0]), "critic": jnp.array([0.5])}
_TASKS = {"a": jnp.array([[0.0, 0.0], [1.0, 1.0]]), "c": jnp.array([[0.0], [1.0]])}


def test_maml_update_on_a_quadratic_matches_the_hand_derived_gradient():
    # Per coordinate: theta' = theta - alpha h (theta - t), so
    #   L(theta') = 1/2 h (1 - alpha h)^2 (theta - t)^2,
    #   dL/dtheta = (1 - alpha h) h (theta' - t) = (1 - alpha h)^2 h (theta - t).
    # actor, alpha 0.1: coordinate 1 (h 2) has 1 - alpha h = 0.8, coordinate 2 (h 1) 0.9;
    # critic, alpha 0.05, h 4: 0.8.
    # task 1 (t = 0): theta - t = (1, -2 | 0.5) -> theta' - t = (0.8, -1.8 | 0.4)
    #   grad = (0.8*2*0.8, 0.9*1*(-1.8) | 0.8*4*0.4) = (1.28, -1.62 | 1.28)
    #   L = 1/2 (2*0.64 + 3.24 + 4*0.16) = 2.58
    # task 2 (t = 1): theta - t = (0, -3 | -0.5) -> theta' - t = (0, -2.7 | -0.4)
    #   grad = (0, 0.9*(-2.7) | 0.8*4*(-0.4)) = (0, -2.43 | -1.28)
    #   L = 1/2 (7.29 + 0.64) = 3.965
    # sum: grad = (1.28, -4.05 | 0), meta-loss 6.545.
    # First order keeps only h (theta' - t): (1.6, -1.8 | 1.6) + (0, -2.7 | -1.6)
    #   = (1.6, -4.5 | 0).
    # Outer SGD step, beta 0.5: actor (1 - 0.64, -2 + 2.025) = (0.36, 0.025), critic 0.5.
    keys = jax.random.split(jax.random.key(0), 2)
    sgd = optax.sgd(0.5)
    update = jax.jit(partial(meta_update, optimizer=sgd, **_QUAD), static_argnames="first_order")
    new, _, metrics, grads = update(_THETA, sgd.init(_THETA), tasks=_TASKS, keys=keys)
    np.testing.assert_allclose(grads["actor"], [1.28, -4.05], rtol=1e-6)
    np.testing.assert_allclose(grads["critic"], [0.0], atol=1e-6)
    np.testing.assert_allclose(metrics["meta_loss"], 6.545, rtol=1e-6)
    np.testing.assert_allclose(new["actor"], [0.36, 0.025], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(new["critic"], [0.5], rtol=1e-6)
    _, _, _, g_fo = update(_THETA, sgd.init(_THETA), tasks=_TASKS, keys=keys, first_order=True)
    np.testing.assert_allclose(g_fo["actor"], [1.6, -4.5], rtol=1e-6)
    np.testing.assert_allclose(g_fo["critic"], [0.0], atol=1e-6)


def test_two_inner_steps_compose_the_inner_map():
    # Two steps: theta - t shrinks by (1 - alpha h)^2, so dL/dtheta = (1 - alpha h)^4 h
    # (theta - t); task 1, actor coordinate 1: 0.8^4 * 2 * 1 = 0.8192.
    keys = jax.random.split(jax.random.key(0), 1)
    one = jax.tree.map(lambda x: x[:1], _TASKS)
    objective = partial(meta_objective, tasks=one, keys=keys, inner_steps=2, **_QUAD)
    g, metrics = jax.jit(jax.grad(objective, has_aux=True))(_THETA)
    np.testing.assert_allclose(g["actor"][0], 0.8**4 * 2.0, rtol=1e-6)
    np.testing.assert_allclose(g["critic"][0], 0.8**4 * 4.0 * 0.5, rtol=1e-6)
    assert metrics["G_outer"].shape == (1,)
    # G_inner is the mean utility of the inner experiences, G_outer the adapted one's.
    # With the utility read off the sampling parameters' first actor coordinate:
    # experiences at 1.0 and 0.8 (one step), then 0.64 after the second step.
    quad = {**_QUAD, "sample_fn": lambda params, task, key: (task, params["actor"][0])}
    _, m = jax.jit(partial(meta_objective, tasks=one, keys=keys, inner_steps=2, **quad))(_THETA)
    np.testing.assert_allclose(m["G_inner"], [0.9], rtol=1e-6)
    np.testing.assert_allclose(m["G_outer"], [0.64], rtol=1e-6)


def test_inner_update_signs_and_step_sizes():
    p = {"actor": jnp.ones(2), "critic": jnp.ones(1), "mixer": jnp.ones(1)}
    g = {"actor": jnp.full(2, 2.0), "critic": jnp.full(1, 2.0), "mixer": jnp.full(1, 2.0)}
    new = inner_update(p, g, 0.1, 0.01)
    np.testing.assert_allclose(new["actor"], 0.8)  # descends: 1 - 0.1 * 2
    np.testing.assert_allclose(new["critic"], 0.98)
    np.testing.assert_allclose(new["mixer"], 0.98)  # everything but the actor: alpha_c


def test_vdrl_inner_step_ascends_the_policy_objective_and_descends_the_critic_loss():
    """One inner VD-RL step (the paper's signs mended): on the same experience, the
    critics' squared error falls and ``sum A~ log pi`` (advantages held) rises."""
    from uavmeta.algos.networks import net_spec
    from uavmeta.algos.train import configured_algorithm
    from uavmeta.config import load_config
    from uavmeta.meta.maml import bound_loss, make_sample_fn
    from uavmeta.meta.tasks import run_key

    cfg = load_config("paper", TINY)
    algorithm = configured_algorithm(cfg)
    spec = net_spec(cfg)
    key = run_key(3)
    layout, task = _layout_and_task(cfg, key)
    params = algorithm.init(jax.random.fold_in(key, 3), spec)
    loss_fn = bound_loss(algorithm, cfg, spec)
    sample_fn = make_sample_fn(cfg, algorithm, layout)

    @jax.jit
    def before_after(p):
        exp, _ = sample_fn(p, task, jax.random.key(5))

        def parts(q):
            _, aux = loss_fn(q, exp)
            return aux["critic_loss"], aux["actor_loss"]

        grads = jax.grad(lambda q: loss_fn(q, exp)[0])(p)
        new = inner_update(p, grads, 1e-2, 1e-3)
        c0, a0 = parts(p)
        c1, _ = parts(new)
        # actor_loss is -sum A~ log pi with A~ from the critic: compare at the old critic.
        _, a1 = parts({**p, "actor": new["actor"]})
        return c0, a0, c1, a1

    c0, a0, c1, a1 = before_after(params)
    assert float(c1) < float(c0)
    assert float(a1) < float(a0)  # -sum A~ log pi fell: sum A~ log pi rose


# ------------------------------------------------------------ the score correction


def _bandit(correction: str, action: int, logits):
    """Meta-objective gradient on a two-armed bandit when the inner experience is the
    action `action` (module docstring of the test below)."""
    rewards = jnp.array([1.0, 0.2])
    key = jax.random.key(0)
    k_inner = jax.random.key_data(jax.random.split(jax.random.split(key, 1)[0], 2)[0])

    def sample_fn(params, task, k):
        # inner experience: one pull of `action`; outer "experience": the whole policy,
        # so that the outer policy-gradient loss has the exact gradient -dR(theta').
        is_inner = jnp.all(jax.random.key_data(k) == k_inner)
        pi = jax.nn.softmax(params["actor"])
        w = jnp.where(is_inner, jax.nn.one_hot(task, 2), pi)
        return w, jnp.sum(pi * rewards)

    def loss_fn(params, w):
        logp = jax.nn.log_softmax(params["actor"])
        return -jnp.sum(jax.lax.stop_gradient(w) * rewards * logp), {}

    def logp_fn(params, w):
        return jnp.sum(w * jax.nn.log_softmax(params["actor"]))

    kw = {"loss_fn": loss_fn, "sample_fn": sample_fn, "logp_fn": logp_fn, "alpha_a": 0.7}
    params = {"actor": logits, "critic": jnp.zeros(1)}
    keys = jax.random.split(key, 1)
    objective = partial(meta_objective, correction=correction, alpha_c=0.1, **kw)
    grad = jax.jit(jax.grad(lambda p, a: objective(p, a[None], keys)[0]))
    return grad(params, jnp.asarray(action))["actor"]


def test_score_correction_makes_the_meta_gradient_unbiased_on_a_bandit():
    """Two arms, rewards (1, 0.2), policy softmax(theta). The inner experience is one pull
    a ~ pi_theta, the inner step REINFORCE: theta'(a) = theta + alpha r_a grad log pi(a).
    The exact meta-objective is F(theta) = sum_a pi_theta(a) R(theta'(a)) with
    R(phi) = sum_b pi_phi(b) r_b. Averaging the estimator over a with weights pi_theta(a)
    (exactly, no sampling) gives the expected meta-gradient: with ``score`` it is -dF,
    with ``none`` it misses sum_a d pi_theta(a) R(theta'(a)) and is biased."""
    logits = jnp.array([0.3, -0.4])
    rewards = jnp.array([1.0, 0.2])
    alpha = 0.7

    def exact_f(theta):
        pi = jax.nn.softmax(theta)
        total = 0.0
        for a in range(2):
            score = jax.nn.one_hot(a, 2) - pi  # grad log pi(a) of a softmax
            adapted = theta + alpha * rewards[a] * score
            total = total + pi[a] * jnp.sum(jax.nn.softmax(adapted) * rewards)
        return total

    want = -jax.grad(exact_f)(logits)
    pi = jax.nn.softmax(logits)
    expected = {c: sum(pi[a] * _bandit(c, a, logits) for a in range(2)) for c in ("none", "score")}
    np.testing.assert_allclose(expected["score"], want, rtol=1e-5, atol=1e-7)
    # plain MAML-RL is off by the missing term, well beyond rounding
    missing = sum(
        jax.grad(lambda t, a=a: jax.nn.softmax(t)[a])(logits)
        * float(
            jnp.sum(
                jax.nn.softmax(logits + alpha * rewards[a] * (jax.nn.one_hot(a, 2) - pi)) * rewards
            )
        )
        for a in range(2)
    )
    np.testing.assert_allclose(expected["none"], want + missing, rtol=1e-5, atol=1e-7)
    assert float(jnp.max(jnp.abs(missing))) > 1e-2


def test_score_correction_uses_a_leave_one_out_baseline():
    # Three tasks of the quadratic with utilities 1, 2, 6 and inner log-probs
    # logp_j = theta_a[0] * (j + 1): the surrogate is -sum_j (G_j - mean of the others)
    # * logp_j, so d/dtheta_a[0] = -[(1 - 4)*1 + (2 - 3.5)*2 + (6 - 1.5)*3] = -7.5.
    utilities = jnp.array([1.0, 2.0, 6.0])
    tasks = {
        "a": jnp.zeros((3, 2)),
        "c": jnp.zeros((3, 1)),
        "u": utilities,
        "w": jnp.array([1.0, 2.0, 3.0]),
    }

    def loss_fn(params, task):
        return 0.0 * jnp.sum(params["actor"]) + 0.0 * jnp.sum(params["critic"]), {}

    kw = {
        "loss_fn": loss_fn,
        "sample_fn": lambda params, task, key: (task, task["u"]),
        "logp_fn": lambda params, task: params["actor"][0] * task["w"],
        "alpha_a": 0.1,
        "alpha_c": 0.1,
    }
    keys = jax.random.split(jax.random.key(0), 3)
    g = {
        c: jax.jit(jax.grad(lambda p, c=c: meta_objective(p, tasks, keys, correction=c, **kw)[0]))(
            _THETA
        )
        for c in ("none", "score")
    }
    np.testing.assert_allclose(g["none"]["actor"], [0.0, 0.0], atol=1e-7)
    np.testing.assert_allclose(g["score"]["actor"], [-7.5, 0.0], rtol=1e-6)
    with pytest.raises(ValueError, match="meta.correction"):
        meta_objective(_THETA, tasks, keys, correction="dice", **kw)


# ------------------------------------------------------------- float64, tiny world


def _tiny_problem(extra=(), sampled=None):
    """(theta, task, key, kwargs of `adapted_objective`) on a tiny world, float64.

    The experiences are collected once with the real sampler (theta's, then the adapted
    parameters'), and the kwargs' ``sample_fn`` replays them by key: they are data to
    the meta-gradient anyway, and the differentiated programs then hold no rollout
    (cheap to compile). `sampled` (the ``"_sampled"`` entry of another call's kwargs,
    same world and seeds, `extra` changing the loss only) reuses that call's world and
    replays its experiences instead of compiling the samplers again.
    """
    from uavmeta.algos.networks import net_spec
    from uavmeta.algos.train import configured_algorithm
    from uavmeta.config import load_config
    from uavmeta.meta.maml import bound_loss, experience_logp, make_sample_fn
    from uavmeta.meta.tasks import run_key

    cfg = load_config("paper", [*TINY, *extra])
    algorithm = configured_algorithm(cfg)
    spec = net_spec(cfg)
    key = run_key(7)
    # `extra` changes the loss only: another call's world is this call's
    layout, task = _layout_and_task(cfg, key) if sampled is None else sampled[2]
    params = algorithm.init(jax.random.fold_in(key, 3), spec)
    params = jax.tree.map(lambda x: x.astype(jnp.float64), params)
    kw = {
        "loss_fn": bound_loss(algorithm, cfg, spec),
        "sample_fn": make_sample_fn(cfg, algorithm, layout),
        "logp_fn": partial(experience_logp, spec=spec),
        "alpha_a": 0.5,
        "alpha_c": 0.05,
    }
    t_key = jax.random.key(11)
    k_in, k_out = jax.random.split(t_key, 2)

    @jax.jit
    def real(p):
        exp, g = kw["sample_fn"](p, task, k_in)
        grads = jax.grad(lambda q: kw["loss_fn"](q, exp)[0])(p)
        adapted = inner_update(p, grads, kw["alpha_a"], kw["alpha_c"])
        exp_out, g_out = kw["sample_fn"](adapted, task, k_out)
        return (exp, g), (exp_out, g_out)

    inner, outer = real(params) if sampled is None else sampled[:2]
    k_in_data = jax.random.key_data(k_in)

    def replay(p, t, k):
        del p, t
        is_inner = jnp.all(jax.random.key_data(k) == k_in_data)
        return jax.tree.map(lambda a, b: jnp.where(is_inner, a, b), inner, outer)

    kw = {**kw, "sample_fn": replay}
    extras = {"_experiences": (inner[0], outer[0]), "_sampled": (inner, outer, (layout, task))}
    return params, task, t_key, {**kw, **extras}


def _random_direction(params, key, block: str):
    leaves, tree = jax.tree.flatten(params[block])
    keys = jax.random.split(key, len(leaves))
    v = [jax.random.normal(k, x.shape, x.dtype) for k, x in zip(keys, leaves, strict=True)]
    sub = jax.tree.unflatten(tree, v)
    return {
        name: (sub if name == block else jax.tree.map(jnp.zeros_like, p))
        for name, p in params.items()
    }


def _dot(a, b):
    return sum(jnp.vdot(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


def _axpy(a, x, y):
    return jax.tree.map(lambda u, v: a * u + v, x, y)


EPS = 1e-5


def _central_differences(f, params, directions):
    """(f(theta + eps v) - f(theta - eps v)) / 2 eps for each direction (vmapped)."""
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *directions)

    def one(v):
        return (f(_axpy(EPS, v, params)) - f(_axpy(-EPS, v, params))) / (2 * EPS)

    return jax.vmap(one)(stacked)


@pytest.fixture(scope="module")
def default_problem():
    """`_tiny_problem()`, sampled once for the module."""
    return _tiny_problem()


@pytest.fixture(scope="module")
def default_loss_pieces(default_problem):
    """Everything the default-loss checks need, from one compiled program."""
    params, task, key, kw = default_problem
    kw = dict(kw)
    loss_fn = kw["loss_fn"]
    exp, exp_out = kw.pop("_experiences")
    kw.pop("_sampled")
    dirs = [_random_direction(params, jax.random.key(100 + i), "actor") for i in range(3)]

    @jax.jit
    def pieces(p):
        def f(q, **extra):
            return adapted_objective(q, task, key, **kw, **extra)[0]

        g_so = jax.grad(f)(p)
        g_fo = jax.grad(partial(f, first_order=True))(p)
        fd = _central_differences(f, p, dirs)
        # the dropped term, computed apart: the same experiences, theta', g' and H v
        inner_grad = jax.grad(lambda q: loss_fn(q, exp)[0])
        adapted = inner_update(p, inner_grad(p), kw["alpha_a"], kw["alpha_c"])
        g_out = jax.grad(lambda q: loss_fn(q, exp_out)[0])(adapted)
        zeros = jax.tree.map(jnp.zeros_like, g_out)
        scaled = inner_update(zeros, g_out, -kw["alpha_a"], -kw["alpha_c"])  # alpha * g'
        _, h_times = jax.jvp(inner_grad, (p,), (scaled,))
        return {"so": g_so, "fo": g_fo, "fd": fd, "g_out": g_out, "h_times": h_times}

    return pieces(params), dirs


@only_x64
def test_x64_second_order_meta_gradient_matches_finite_differences_for_the_actors(
    default_loss_pieces,
):
    """Along actor directions the learner's loss is a genuine function of theta (the
    advantages it holds constant depend on the critics only), so central differences of
    the post-adaptation loss measure the meta-gradient, second-order term included."""
    got, dirs = default_loss_pieces
    for v, fd in zip(dirs, np.asarray(got["fd"]), strict=True):
        np.testing.assert_allclose(float(_dot(got["so"], v)), fd, rtol=1e-6, atol=1e-9)
        # the second-order term is not negligible here: first order misses it
        assert abs(float(_dot(got["fo"], v)) - fd) > 1e-4 * max(1.0, abs(fd))


@only_x64
def test_x64_first_order_differs_from_second_order_by_the_dropped_term(default_loss_pieces):
    """g_SO - g_FO = -H (alpha * g'): H the Hessian of the inner loss at theta, g' the
    gradient of the outer loss at theta' (both as autodiff sees the learner's loss),
    alpha the per-block inner step sizes."""
    got, _ = default_loss_pieces
    for a, b in zip(jax.tree.leaves(got["fo"]), jax.tree.leaves(got["g_out"]), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)  # first order is g'
    diff = jax.tree.map(lambda a, b: a - b, got["so"], got["fo"])
    want = jax.tree.map(lambda h: -h, got["h_times"])
    for a, b in zip(jax.tree.leaves(diff), jax.tree.leaves(want), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)
    assert max(float(jnp.max(jnp.abs(x))) for x in jax.tree.leaves(diff)) > 1e-6


@only_x64
def test_x64_second_order_meta_gradient_matches_finite_differences_for_the_critics(
    default_problem,
):
    """With a critic loss whose target is data, the critic block of the meta-gradient is
    the gradient of the post-adaptation critic loss through the inner critic step.
    (The experiences are the default problem's: lambda enters the loss only, and the
    replayed experiences are data to the meta-gradient whichever loss adapted theta.)"""
    params, task, key, kw = _tiny_problem(GENUINE_CRITIC, sampled=default_problem[3]["_sampled"])
    kw.pop("_experiences")
    kw.pop("_sampled")
    dirs = [_random_direction(params, jax.random.key(200 + i), "critic") for i in range(3)]

    @jax.jit
    def pieces(p):
        def critic_part(q):
            return adapted_objective(q, task, key, **kw)[1]["aux"]["critic_loss"]

        grad = jax.grad(lambda q: adapted_objective(q, task, key, **kw)[0])(p)
        return grad, _central_differences(critic_part, p, dirs)

    grad, fds = pieces(params)
    for v, fd in zip(dirs, np.asarray(fds), strict=True):
        np.testing.assert_allclose(float(_dot(grad, v)), fd, rtol=1e-6, atol=1e-9)


@pytest.fixture(scope="module")
def float64_run():
    if X64:
        pytest.skip("this process already runs in float64")
    env = dict(os.environ, JAX_ENABLE_X64="1")
    return run_pytest(__file__, "x64", env, timeout=900)


@only_f32
def test_float64_meta_gradient_checks_pass(float64_run):
    proc = float64_run
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]
    assert "3 passed" in proc.stdout, proc.stdout[-2000:]


def test_a_meta_chunk_past_its_limit_leaves_the_state_as_the_limit_left_it():
    """As the trainers' chunks: ``run(state, layout, 5 iterations' tasks, limit=3)`` is
    exactly ``run`` over the first 3, or the last, shorter chunk of a meta-training run
    would make an unrecorded outer step."""
    from uavmeta.config import load_config
    from uavmeta.meta.maml import make_meta_trainer
    from uavmeta.meta.tasks import run_key, run_layout

    cfg = load_config("paper", [*TINY, "meta.tasks=2", "meta.first_order=true"])
    trainer = make_meta_trainer(cfg)
    key = run_key(3)
    layout = jax.jit(run_layout, static_argnums=1)(key, cfg)
    tasks = trainer.tasks(key, 0, 5)
    state = trainer.init(key)
    run = jax.jit(trainer.run, static_argnums=3)
    three, m3 = run(state, layout, jax.tree.map(lambda x: x[:3], tasks), None)
    capped, m5 = run(state, layout, tasks, 3)
    assert int(capped.iteration) == 3 == int(three.iteration)
    for a, b in zip(jax.tree.leaves(capped), jax.tree.leaves(three), strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(m5["meta_loss"][:3], m3["meta_loss"])
