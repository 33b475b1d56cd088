"""auv-lmpc: Lyapunov-based model predictive control for trajectory tracking of AUVs.

Data flow (the package mirrors the block diagram)::

    vehicle (model, TOML)  ──►  reference (curve → feasible x_d, tau_R)
          │                          │
          ▼                          ▼
    controllers: backstepping h(x), V(x)  ──►  LMPC (OCP + contraction, fallback)
          │
          ▼
    simulation: plant (DOP853, disturbances) ◄─► controller, sampled, ZOH
          │
          ▼
    results / metrics / plots  ──►  CLI (auv-lmpc run, scenarios)
"""

__version__ = "0.1.0"
