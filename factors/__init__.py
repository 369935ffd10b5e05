"""GTSAM factors of pfep-graph, usable in any ``gtsam.NonlinearFactorGraph``.

* :func:`platform_dynamics_factor`: states k and k+1 and the platform-error
  key(s); residual ``x_{k+1} - f(x_k, telemetry, u)``, Jacobians
  ``-Phi, I, -Phi_u``.
* :func:`radar_factor`: one scalar range / azimuth / elevation / range-rate
  (or any :data:`pfep_graph.physics.observables.KINDS`) observation of state k with that
  station's measurement-bias and location keys; Jacobians H, G.
* :func:`gnss_factor`: one GNSS position or velocity fix (ECEF 3-vector with its 3 x 3
  covariance) of state k with the receiver's bias key.
* :func:`bias_prior`: the prior of a bias block (unit sigma: every bias is
  scaled by its prior sigma inside the graph).
* :func:`equivalent_observation_factor`: a unary observation of one bias
  component with variance q (report 2-35); for q < 0 (k > 1) see
  :func:`folded_prior_sigma`.
* :func:`noise_free_model`: the constrained noise model of the report's
  noise-free dynamics and liftoff prior (an exact constraint).

Residuals and Jacobians come from :func:`pfep_graph.physics.dynamics.propagate_spans`
and :func:`pfep_graph.physics.observables.observe`, the functions the sequential filter's
linearisation calls (one physics, two estimators). Bias blocks hold values
divided by their prior sigmas.

May import: :mod:`pfep_graph.errors` and :mod:`pfep_graph.physics` only (and gtsam, numpy):
the factors sit above the physics and below the estimators that build graphs of them
(docs/design.md, "Layers").
"""
from .dynamics import platform_dynamics_factor
from .noise import noise_free_model
from .priors import bias_prior, equivalent_observation_factor, folded_prior_sigma, state_prior
from .gnss import gnss_factor
from .radar import radar_factor

__all__ = ["platform_dynamics_factor", "radar_factor", "gnss_factor", "bias_prior", "state_prior",
           "equivalent_observation_factor", "folded_prior_sigma", "noise_free_model"]
