"""The classic Runge–Kutta step, for numbers and for symbolic expressions alike (the
reference TMT dynamics integrate with it, and so does the exact transcription's CasADi
model of the vault: `mjvault.optimize.exact`)."""


def rk4_step(fun, t, y, h):
    """One classic Runge–Kutta step of length h for y' = fun(t, y)."""
    k1 = fun(t, y)
    k2 = fun(t + 0.5 * h, y + 0.5 * h * k1)
    k3 = fun(t + 0.5 * h, y + 0.5 * h * k2)
    k4 = fun(t + h, y + h * k3)
    return y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
