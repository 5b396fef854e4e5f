"""Lower bound on the particle's position RMS under `eqtrack evaluate`'s protocol (issue 4's goal), and the
training objective's own optimum there (issue 15 §5).

For the references and initial states `eqtrack evaluate --system particle` uses (same n, seed, initial
scale), solve per trajectory and axis the exact optimal-control problem over the first `horizon` s:

    min_u  sum_k (r_k - r_d(t_k))^2   s.t.  r_{k+1} = r_k + v_k dt + u_k dt^2 / 2m,  v_{k+1} = v_k + u_k dt / m,
           |u_k| <= u_max

- the particle's own zero-order-hold step (particle.py, exact) and force limit. r is affine in u, so this
is box-constrained linear least squares (scipy's lsq_linear). No controller that acts once per period can
do better on those samples, and samples after the horizon add >= 0, so sqrt(sum of minima / (N T))
lower-bounds the position RMS of ANY controller, aggregated like Table I (one RMS over all trajectories'
samples, protocol.py). The horizon is long enough once the bound stops growing with it.

particle_reward_optimum asks what the training objective itself is best at on the same samples: the MDP's
discounted return maximised over the commands (with the reference known), its plan's position RMS, and every
given controller's return beside it (bench/particle_bound.py --reward-optimum).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from ..systems import make_system
from ..tracking import TrackingState, reward
from .protocol import initial_states, make_references


def axis_minimum(r0: float, v0: float, r_d: np.ndarray, dt: float, m: float, u_max: float):
    """(min sum_{k<K} (r_k - r_d[k])^2 with |u| <= u_max, the optimal u_0..u_{K-2}), K = len(r_d)."""
    # lazy: scipy is slow to import; only this function needs it
    from scipy.optimize import lsq_linear

    K = len(r_d)
    k = np.arange(K)
    free = r0 + v0 * dt * k
    lag = k[:, None] - k[None, :]  # r_k = free_k + sum_{j<k} u_j dt^2 (k - j - 1/2) / m
    G = np.where(lag > 0, (lag - 0.5) * dt * dt / m, 0.0)
    sol = lsq_linear(G[1:, :K - 1], r_d[1:] - free[1:], bounds=(-u_max, u_max), method="bvls")
    return float((r0 - r_d[0]) ** 2 + 2.0 * sol.cost), sol.x


def _particle_problem(n: int, seed: int, duration: float, horizon: float, initial_scale: float):
    """The evaluation's references sampled over the horizon and its initial states (shared by both bounds)."""
    system = make_system("particle")
    refs, duration, _ = make_references(system, n, seed, duration)
    x_d0, _ = jax.vmap(lambda r: r.sample(0.0))(refs)
    x0 = initial_states(system, x_d0, seed, initial_scale)
    T, K = int(round(duration / system.dt)), min(int(round(horizon / system.dt)), int(round(duration / system.dt)))
    times = jnp.arange(K, dtype=jnp.float32) * system.dt
    x_d, u_d = jax.vmap(lambda r: jax.vmap(r.sample)(times))(refs)  # (n, K, ...)
    return system, x0, x_d, u_d, T, K, duration


def particle_position_bound(n: int = 20, seed: int = 0, duration: float = 100.0, horizon: float = 10.0,
                            initial_scale: float = 1.0, check: bool = True) -> dict:
    """{'position_cm': bound, ...protocol}: the lower bound above for evaluate's n references and x_0.

    check: fly the first trajectory's optimal commands through system.step and require the same cost
    (the bound's model is the system's own dynamics, not a copy that could drift from it)."""
    system, x0, x_d, _, T, K, duration = _particle_problem(n, seed, duration, horizon, initial_scale)
    dt, m = system.dt, system.profile.physical.mass
    lo, hi = np.asarray(system.u_lower, np.float64), np.asarray(system.u_upper, np.float64)
    if not (np.allclose(lo, -hi) and np.allclose(hi, hi[0])):
        raise ValueError("the bound assumes symmetric, equal per-axis force limits")
    u_max = float(hi[0])
    r_d_all = np.asarray(x_d.r, np.float64)  # (n, K, 3)
    total = 0.0
    for i in range(n):
        r0, v0 = np.asarray(x0.r[i], np.float64), np.asarray(x0.v[i], np.float64)
        sols = [axis_minimum(r0[a], v0[a], r_d_all[i, :, a], dt, m, u_max) for a in range(3)]
        cost = sum(c for c, _ in sols)
        total += cost
        if check and i == 0:
            u = np.stack([x for _, x in sols], axis=1)
            x = jax.tree_util.tree_map(lambda a: a[0], x0)
            flown = float(np.sum((np.asarray(x.r, np.float64) - r_d_all[0, 0]) ** 2))
            for k in range(K - 1):
                x = system.step(x, jnp.asarray(u[k], jnp.float32))
                flown += float(np.sum((np.asarray(x.r, np.float64) - r_d_all[0, k + 1]) ** 2))
            if not abs(flown - cost) <= 1e-3 * cost + 1e-6:
                raise AssertionError(f"bound model disagrees with system.step: {flown} vs {cost}")
    return {"position_cm": 100.0 * float(np.sqrt(total / (n * T))), "trajectories": n, "seed": seed,
            "duration_s": duration, "horizon_s": K * dt, "initial_scale": initial_scale, "u_max": u_max}


def _discounted_objective(system, gamma: float):
    """(x0, x_d (K), u_d (K), u (K)) -> (Σ_k γ^k [J_X(x_k, x_d,k) + J_U(u_k, u_d,k)], Σ_k |r_k - r_d,k|²):
    the training MDP's return (tracking.reward, negated) from x0 under the commands u, over K periods."""
    def objective(x0, x_d, u_d, u):
        def body(carry, inp):
            x, w = carry
            xd, ud, uk, k = inp
            cost = -reward(system, TrackingState(x=x, x_d=xd, u_d=ud, t=k), uk)
            sq = jnp.sum((x.r - xd.r) ** 2)
            return (system.step(x, uk), w * gamma), (w * cost, sq)

        K = u.shape[0]
        w0 = jnp.ones((), jnp.result_type(x0.r))  # γ^0, in the objective's dtype (float64 for the solver)
        _, (costs, sq) = jax.lax.scan(body, (x0, w0), (x_d, u_d, u, jnp.arange(K, dtype=jnp.int32)))
        return jnp.sum(costs), jnp.sum(sq)

    return objective


def particle_reward_optimum(n: int = 20, seed: int = 0, duration: float = 100.0, horizon: float = 20.0,
                            gamma: float = 0.99, initial_scale: float = 1.0, commands=None,
                            maxiter: int = 3000, start_from: str | None = None) -> dict:
    """The best the training objective itself asks for, on evaluate's references and initial states.

    Per trajectory, the open-loop problem  min_u Σ_{k<K} γ^k [J_X(x_k, x_d(t_k)) + J_U(u_k, u_d(t_k))]  with the
    particle's own step and force limit (L-BFGS-B in float64 on the stacked commands, jax gradients), started from
    the per-axis position-optimal commands of particle_position_bound, or with `start_from` NAME from the commands
    that `commands[NAME]` flies (two starts show how far apart the local optima lie). The exact optimum knows the
    whole reference ahead, so its return bounds any controller's from the same x_0; with exponential discounting the
    plan is time-consistent (re-planned from any later state it continues the same way), so its trajectory is what
    an optimal policy of the training MDP would fly given the reference's future. `position_cm` is a plan's
    position RMS aggregated like particle_position_bound (samples up to the horizon, over n·T). The objective is
    non-convex (the tanh bonus of α), so the solver returns a local optimum, whose objective should still come out
    below every closed-loop controller's (`commands`: {name: command(s) -> u}, each flown as evaluate flies it over
    the same horizon and reported alike; the test checks it for pd).
    """
    # lazy: scipy is slow to import; only this function needs it
    from scipy.optimize import minimize

    system, x0, x_d, u_d, T, K, duration = _particle_problem(n, seed, duration, horizon, initial_scale)
    lo, hi = np.asarray(system.u_lower, np.float64), np.asarray(system.u_upper, np.float64)

    def fly(command):  # as evaluate flies it (float32): the commands u_k, (n, K, 3)
        def one(x0_i, xd_i, ud_i):
            def body(x, inp):
                xd, ud, k = inp
                u = command(TrackingState(x=x, x_d=xd, u_d=ud, t=k))
                return system.step(x, u), u
            return jax.lax.scan(body, x0_i, (xd_i, ud_i, jnp.arange(K, dtype=jnp.int32)))[1]
        return np.asarray(jax.jit(jax.vmap(one))(x0, x_d, u_d), np.float64)

    flown = {name: fly(c) for name, c in (commands or {}).items()}
    if start_from is not None:
        if start_from not in flown:
            raise ValueError(f"start_from {start_from!r} is not one of the commands {sorted(flown)}")
        start = flown[start_from]
    else:  # the per-axis position-optimal commands (the first bound's solution), the last period's u_d + 1e-3
        # (off u_d, where |u - u_d| has no gradient)
        r0, v0 = np.asarray(x0.r, np.float64), np.asarray(x0.v, np.float64)
        r_d = np.asarray(x_d.r, np.float64)
        m = system.profile.physical.mass
        start = np.asarray(u_d, np.float64) + 1e-3
        for i in range(n):
            for a in range(3):
                start[i, :K - 1, a] = axis_minimum(r0[i, a], v0[i, a], r_d[i, :, a], system.dt, m, hi[a])[1]
    shape = start.shape

    # the objective in float64: in float32 its changes along a line search drown in rounding (L-BFGS-B stops
    # "ABNORMAL" within a few iterations)
    with jax.enable_x64(True):
        as64 = lambda tree: jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float64), tree)  # noqa: E731
        x0_, x_d_, u_d_ = as64(x0), as64(x_d), as64(u_d)
        objective = jax.vmap(_discounted_objective(system, gamma))
        batched = jax.jit(lambda u: objective(x0_, x_d_, u_d_, u))
        value_and_grad = jax.jit(jax.value_and_grad(lambda u: jnp.sum(objective(x0_, x_d_, u_d_, u)[0])))
        jitter = np.random.default_rng(0)

        def fun(flat):
            u = flat.reshape(shape)
            v, g = value_and_grad(jnp.asarray(u))
            for scale in (1e-9, 1e-7, 1e-5):
                # |y| has no gradient at y = 0 (nan through the whole scan), where an exact tracking optimum
                # sits; there the gradient of a point 1e-9..1e-5 N away stands for it, the value is u's own
                if np.all(np.isfinite(np.asarray(g))):
                    break
                _, g = value_and_grad(jnp.asarray(np.clip(u + scale * jitter.standard_normal(shape), lo, hi)))
            g = np.asarray(g, np.float64).ravel()
            if not (np.isfinite(float(v)) and np.all(np.isfinite(g))):
                raise FloatingPointError("particle_reward_optimum: non-finite objective or gradient")
            return float(v), g

        bounds = list(zip(np.broadcast_to(lo, shape).ravel(), np.broadcast_to(hi, shape).ravel()))
        sol = minimize(fun, start.ravel(), jac=True, method="L-BFGS-B", bounds=bounds,
                       options={"maxiter": maxiter, "maxfun": 2 * maxiter, "ftol": 0.0, "gtol": 0.0})

        def summary(u):
            cost, sq = batched(jnp.asarray(u))
            return {"objective": float(jnp.mean(cost)),
                    "position_cm": 100.0 * float(np.sqrt(float(jnp.sum(sq)) / (n * T)))}

        out = {"optimum": summary(sol.x.reshape(shape)), "start": summary(start),
               "solver": {"iterations": int(sol.nit), "converged": bool(sol.success), "message": str(sol.message)},
               "controllers": {name: summary(u) for name, u in flown.items()},
               "trajectories": n, "seed": seed, "duration_s": duration, "horizon_s": K * system.dt, "gamma": gamma,
               "initial_scale": initial_scale}
    return out
