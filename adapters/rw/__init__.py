"""Native Roberson-Wittenburg solver (paper, Section 3): topology matrices, vectorised dynamics, RK4.

``matrices``: S, T, body-joint vectors C and path vectors d = -C T; ``dynamics``: beta, alpha, the
velocity-product terms and eq. (28) Z nu' = z + [0; tau], with an efficient mixed-dynamics solver;
``integrator``: fixed-step RK4 of the free base; ``adapter``: :class:`RWEngine`.
"""
