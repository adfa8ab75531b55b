"""PNG figures in the style of the paper's Fig 2 (terrain fit), Fig 3 (altitude, speed, altitude error)
and Fig 4 (inputs), all against downrange. Inputs are plain arrays so core runs and bags plot alike."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def fig_terrain(out: Path, sample_px_m, sample_elev_m, dense_px_m, dense_dem_m, model_px_m, model_elev_m,
                title: str = "") -> Path:
    """Fig 2: DEM samples used by the fit, the fitted cosine series, and the DEM along the path."""
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(dense_px_m, dense_dem_m, color="0.6", lw=1, label="DEM along path (bilinear)")
    ax.plot(model_px_m, model_elev_m, color="C0", lw=1.6, label="cosine-series model")
    ax.plot(sample_px_m, sample_elev_m, "o", ms=4, color="C3", label="fit samples")
    ax.set_xlabel("downrange p_x [m]")
    ax.set_ylabel("elevation [m]")
    ax.set_title(title or "Elevation model (Fig 2)")
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, out)


def fig_tracking(out: Path, p_x_m, h_m, h_r_m, h_dem_m, V_T_mps, V_min_mps: float, V_bar_mps: float) -> Path:
    """Fig 3: altitude with reference and terrain, true airspeed, altitude error e_h = h_r - h."""
    fig, axs = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    axs[0].plot(p_x_m, h_dem_m, color="0.5", lw=1, label="terrain (DEM)")
    axs[0].plot(p_x_m, h_m, color="C0", lw=1.4, label="altitude h")
    axs[0].plot(p_x_m, h_r_m, "--", color="C1", lw=1.2, label="reference h_r")
    axs[0].set_ylabel("altitude [m]")
    axs[0].legend()
    axs[1].plot(p_x_m, V_T_mps, color="C0")
    axs[1].axhline(V_min_mps, color="C3", ls=":", label="V_T,min")
    axs[1].axhline(V_bar_mps, color="0.5", ls="--", label="nominal")
    axs[1].set_ylabel("V_T [m/s]")
    axs[1].legend()
    axs[2].plot(p_x_m, np.asarray(h_r_m) - np.asarray(h_m), color="C0")
    axs[2].set_ylabel("e_h = h_r - h [m]")
    axs[2].set_xlabel("downrange p_x [m]")
    for ax in axs:
        ax.grid(alpha=0.3)
    axs[0].set_title("Altitude, true airspeed and altitude error (Fig 3)")
    return _save(fig, out)


def fig_inputs(out: Path, p_x_m, u_n, u_lo_n, u_hi_n) -> Path:
    """Fig 4: pseudo-controls u1, u2 with their bounds."""
    u_n = np.asarray(u_n).reshape(-1, 2)
    fig, axs = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for i, ax in enumerate(axs):
        ax.step(p_x_m[: len(u_n)], u_n[:, i], where="post", color="C0")
        ax.axhline(u_lo_n[i], color="C3", ls=":")
        ax.axhline(u_hi_n[i], color="C3", ls=":")
        ax.set_ylabel(f"u{i + 1} [N]")
        ax.grid(alpha=0.3)
    axs[1].set_xlabel("downrange p_x [m]")
    axs[0].set_title("Inputs (Fig 4)")
    return _save(fig, out)


def fig_ground(out: Path, p_x_m, h_dem_m, h_ground_m, h_m, clearance_m: float, estimate=None,
               title: str = "") -> Path:
    """The ground is not the DEM: the DEM and the true ground under the flight with the estimate of the
    terrain estimator (mean +- 2 sigma at each tick's state; `estimate` (K, 3): p_x, g_hat, sigma), and the
    sensor's height above the true ground against h_c +- 2 m."""
    p_x_m, h_dem_m, h_ground_m, h_m = (np.asarray(a, dtype=float) for a in (p_x_m, h_dem_m, h_ground_m, h_m))
    fig, axs = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    axs[0].plot(p_x_m, h_dem_m, color="0.55", lw=1.2, label="DEM")
    axs[0].plot(p_x_m, h_ground_m, color="C2", lw=1.2, label="true ground")
    if estimate is not None and len(estimate):
        e = np.asarray(estimate, dtype=float)
        axs[0].plot(e[:, 0], e[:, 1], "--", color="C1", lw=1.0, label="estimate")
        axs[0].fill_between(e[:, 0], e[:, 1] - 2 * e[:, 2], e[:, 1] + 2 * e[:, 2], color="C1", alpha=0.2, lw=0)
    axs[0].set_ylabel("elevation [m]")
    axs[0].legend()
    axs[1].plot(p_x_m, h_m - h_ground_m, color="C0", lw=1.2, label="sensor height above the true ground")
    axs[1].plot(p_x_m, h_m - h_dem_m, color="0.55", lw=0.8, label="... above the DEM")
    for v in (clearance_m - 2.0, clearance_m + 2.0):
        axs[1].axhline(v, color="C3", ls=":", lw=1)
    axs[1].set_ylabel("height [m]")
    axs[1].set_xlabel("downrange p_x [m]")
    axs[1].legend()
    for ax in axs:
        ax.grid(alpha=0.3)
    axs[0].set_title(title or "DEM, true ground, estimate and the flown sensor height")
    return _save(fig, out)


def _save(fig, out: Path) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def run_figures(out_dir: Path, fit, p_x_m, h_m, V_T_mps, u_n, h_r_m, h_dem_m, config) -> list[Path]:
    """All three figures of a run flown over TerrainFit `fit`."""
    from ..core.vehicle.point_mass import input_bounds

    out_dir = Path(out_dir)
    model_px = np.linspace(0.0, fit.model.length_m, 1000)
    u_lo, u_hi = input_bounds(config.vehicle)
    return [
        fig_terrain(out_dir / "fig2_terrain.png", fit.sample_p_x_m, fit.sample_h_t_m, fit.dense_p_x_m,
                    fit.dense_dem_m, model_px, fit.model.h_t(model_px),
                    title=f"Elevation model: L = {fit.model.length_m:.0f} m, M = {len(fit.sample_p_x_m)}, "
                          f"n = {len(fit.model.coefficients) - 1}"),
        fig_tracking(out_dir / "fig3_tracking.png", p_x_m, h_m, h_r_m, h_dem_m, V_T_mps,
                     config.vehicle.min_speed_mps, config.vehicle.nominal_speed_mps),
        fig_inputs(out_dir / "fig4_inputs.png", p_x_m, u_n, u_lo, u_hi),
    ]
