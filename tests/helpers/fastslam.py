"""FastSLAM references several filters' tests share: the step written particle by particle, and
the planted yaw-rate offset a control offset must learn."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from slamkit.filtering.fastslam import ParticleSet, psd_sqrt
from slamkit.geometry import wrap
from slamkit.types import Estimate, Log

from .worlds import small_world


def reference_step(ps, model, sensor, u, Q, dt, cols, z, R, variant, draws, motion_noise="control"):  # type: ignore[no-untyped-def]
    """FastSLAM 1.0 / 2.0 written particle by particle, observation by observation."""
    N = len(ps.poses)
    poses, mu, Sig = ps.poses.copy(), ps.mu.copy(), ps.Sigma.copy()
    seen, log_w = ps.seen.copy(), ps.log_w.copy()
    A = psd_sqrt(Q)
    U = np.broadcast_to(np.asarray(u, dtype=float), (N, np.shape(u)[-1]))
    for i in range(N):  # the reference loop over particles
        x_prev = ps.poses[i]
        u = U[i]  # one control for all particles, or each its own (a control offset)
        if motion_noise == "pose":  # x = f(x, u) + w, w ~ N(0, G Q Gᵀ) drawn as G chol(Q) ε
            _, G = model.jacobians(x_prev, u, dt)
            sampled = model.predict(x_prev, u, dt) + G @ A @ draws.motion[i]
            sampled[2] = wrap(sampled[2])
        else:
            sampled = model.predict(x_prev, u + A @ draws.motion[i], dt)
        mapped = [j for j in range(len(cols)) if seen[i, cols[j]]]
        if variant == "2.0" and mapped:
            xh = model.predict(x_prev, u, dt)
            _, G = model.jacobians(x_prev, u, dt)
            Px = G @ Q @ G.T
            Hs, nus, blocks = [], [], []
            for j in mapped:
                c = cols[j]
                Hx, Hm = sensor.jacobians(xh, mu[i, c])
                nus.append(sensor.residual(z[j], sensor.h(xh, mu[i, c])))
                Hs.append(Hx)
                blocks.append((c, Hm))
            H = np.vstack(Hs)
            nu = np.concatenate(nus)
            m = sensor.dim
            Qz = np.zeros((len(mapped) * m, len(mapped) * m))
            for a, (ca, Ha) in enumerate(blocks):
                for b, (cb, Hb) in enumerate(blocks):
                    if ca == cb:
                        Qz[a * m : (a + 1) * m, b * m : (b + 1) * m] = Ha @ Sig[i, ca] @ Hb.T
                Qz[a * m : (a + 1) * m, a * m : (a + 1) * m] += R[mapped[a]]
            S = H @ Px @ H.T + Qz
            K = Px @ H.T @ np.linalg.inv(S)
            mux = xh + K @ nu
            IKH = np.eye(3) - K @ H
            Sx = IKH @ Px @ IKH.T + K @ Qz @ K.T
            # the draw: x = μ + A L ε with A = G chol(Q), L Lᵀ = M⁻¹, M = I + Aᵀ Hᵀ Q_z⁻¹ H A
            # (A M⁻¹ Aᵀ = Sx by the matrix inversion lemma, checked here too)
            Ag = G @ A
            Mx = np.eye(Ag.shape[1]) + Ag.T @ H.T @ np.linalg.solve(Qz, H @ Ag)
            root = Ag @ np.linalg.cholesky(np.linalg.inv(Mx))
            np.testing.assert_allclose(root @ root.T, Sx, atol=1e-12)
            x = mux + root @ draws.proposal[i][: Ag.shape[1]]
            x[2] = wrap(x[2])
            _, logdet = np.linalg.slogdet(S)
            log_w[i] += -0.5 * (nu @ np.linalg.solve(S, nu) + logdet + len(nu) * np.log(2 * np.pi))
        else:
            x = sampled
        poses[i] = x
        for j in range(len(cols)):
            c = cols[j]
            if not seen[i, c]:
                mu[i, c] = sensor.inverse(x, z[j])
                _, Gz = sensor.inverse_jacobians(x, z[j])
                Sig[i, c] = Gz @ R[j] @ Gz.T
                seen[i, c] = True
                continue
            _, Hm = sensor.jacobians(x, mu[i, c])
            nu = sensor.residual(z[j], sensor.h(x, mu[i, c]))
            S = Hm @ Sig[i, c] @ Hm.T + R[j]
            K = Sig[i, c] @ Hm.T @ np.linalg.inv(S)
            if variant == "1.0":
                log_w[i] += -0.5 * (
                    nu @ np.linalg.solve(S, nu) + np.log(np.linalg.det(S)) + 2 * np.log(2 * np.pi)
                )
            mu[i, c] = mu[i, c] + K @ nu
            Sig[i, c] = Sig[i, c] - K @ S @ K.T
    return ParticleSet(poses, mu=mu, Sigma=Sig, seen=seen, log_w=log_w)


def check_learns_a_yaw_rate_offset(
    run: Callable[[Log, np.random.Generator, tuple[float, ...] | None], Estimate],
) -> None:
    """The small world's odometry reports 0.05 rad/s more yaw rate than was driven (σ_ω is
    0.02 rad/s per step). ``run(log, rng, control_bias_sigmas)`` without a control offset and
    with ``(0, 0.02)``: with it, the offset's weighted mean over the last 100 steps is within
    0.01 rad/s of −0.05 on each of 3 seeds, and the pose RMSE under half the plain filter's
    (FastSLAM's and UFastSLAM's tests)."""
    for seed in range(3):
        log = small_world(np.random.default_rng(400 + seed), steps=300)
        log = log.replace(controls=log.controls + np.array([0.0, 0.05]))
        assert log.truth is not None
        rmse = []
        for sigmas in (None, (0.0, 0.02)):
            est = run(log, np.random.default_rng(seed), sigmas)
            err = np.linalg.norm(est.poses[:, :2] - log.truth.poses[:, :2], axis=1)
            rmse.append(float(np.sqrt(np.mean(err**2))))
        b = np.asarray(est.params["control_bias_mean"])
        assert b.shape == (log.num_poses, 2)
        assert abs(b[-100:, 1].mean() + 0.05) < 0.01
        assert rmse[1] < 0.5 * rmse[0], rmse
