"""Model predictive control: the linear MPC and the nonlinear oracle, one idea per module.

- :mod:`~controllers.mpc.linear`: ``linear-mpc``, the controller (economic objective, soft
  comfort band, disturbance forecasts, offset-free bias, fallbacks).
- :mod:`~controllers.mpc.qp`: its quadratic program, built once in cvxpy and solved by OSQP.
- :mod:`~controllers.mpc.models`: where its prediction model comes from, behind one protocol:
  ``LinearizationSource`` (the plant's model linearised) or ``ARXSource`` (an ARX model of
  the observations), each with its own options.
- :mod:`~controllers.mpc.arx`: ARX models and their least-squares fit to logged data.
- :mod:`~controllers.mpc.identification`: identifying an ARX model online (the warm-up).
- :mod:`~controllers.mpc.nonlinear`: ``nonlinear-mpc``, the casadi/ipopt oracle on the plant's
  exact model with perfect forecasts.

The linearisation itself (:mod:`controllers.linearize`) and the estimators
(:mod:`controllers.estimators`) sit one level up: LQR uses them too.

>>> from controllers.mpc.linear import LinearMPCController
>>> from controllers.mpc.models import ARXSource
>>> ctrl = LinearMPCController(model_source=ARXSource(orders=(2, 3, 2), warmup_steps=96))

The package itself imports nothing, so the oracle does not load cvxpy.
"""
