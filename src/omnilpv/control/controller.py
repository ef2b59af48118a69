"""The controller as one object that runs sample by sample: ``init(qr0)``, then ``step(q, pd, dpd, ddpd)``.
The Python twin of the generated C controller (``omnilpv_init`` / ``omnilpv_step`` of
:func:`omnilpv.export_c`) and of the compiled kernels' controller: feedforward (23)-(26),
the switched scheduled gain (43), ``u = sat(u^r - K e)`` (28), then the reference model
(7)-(12) advanced one sample on the held measurement. The NumPy engine and the MuJoCo loop
run it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..robot.reference import feedforward, reference_derivative
from .design import Design
from .schedule import saturate

__all__ = ["Controller", "rk4_step", "STATUS_OK", "STATUS_NONFINITE_INPUT", "STATUS_NONFINITE_REFERENCE"]

#: Status codes of :meth:`Controller.step`, those of the generated C (``OMNILPV_STATUS_*``).
STATUS_OK = 0
STATUS_NONFINITE_INPUT = 1
STATUS_NONFINITE_REFERENCE = 2


def rk4_step(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray, h: float) -> np.ndarray:
    """One classical Runge-Kutta step of ``x' = f(x)`` of length ``h`` (a new array)."""
    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    return x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


class Controller:
    """The sampled-data controller of a design at ``rate`` Hz, with the C API's names.

    Parameters
    ----------
    design
        A certified :class:`~omnilpv.control.design.Design`.
    rate
        Controller rate [Hz]; the reference model advances ``1 / rate`` per step.

    Attributes
    ----------
    qr : (6,) reference-model state at the next sample
    ur : (4,) feedforward of the last sample [V]
    region : heading sector whose gains the last sample used
    saturated : bit ``j`` set when wheel ``j`` was clipped at the last sample
    samples : samples taken since :meth:`init`
    status : status of the last :meth:`step` (``STATUS_OK`` or a ``STATUS_NONFINITE_*``)
    """

    def __init__(self, design: Design, rate: float) -> None:
        self.design = design
        self.dt = 1.0 / rate
        self._co = design.coefficients
        self._schedule = design.schedule
        self.qr = np.zeros(6)
        self.ur = np.zeros(4)
        self.region = 0
        self.saturated = 0
        self.samples = 0
        self.status = STATUS_OK

    def init(self, qr0: np.ndarray) -> None:
        """Start the reference model at ``qr0`` (``omnilpv_init``)."""
        self.qr = np.array(qr0, dtype=float)
        self.ur = np.zeros(4)
        self.region = 0
        self.saturated = 0
        self.samples = 0
        self.status = STATUS_OK

    def step(self, q: np.ndarray, pd: np.ndarray, dpd: np.ndarray, ddpd: np.ndarray) -> np.ndarray:
        """One sample (``omnilpv_step``): the voltages ``u`` for the measured state ``q``.

        ``pd`` is the desired pose at ``t_k`` (checked, not used by the law), ``dpd`` and
        ``ddpd`` its rates at the hold interval's mid-point. A non-finite input or reference
        state gives zero voltages, leaves the state unchanged and sets :attr:`status`.
        """
        q = np.asarray(q, dtype=float)
        if not all(np.all(np.isfinite(a)) for a in (q, pd, dpd, ddpd, self.qr)):
            self.status = STATUS_NONFINITE_INPUT
            return np.zeros(4)
        co = self._co
        ur = feedforward(q, dpd, ddpd, co)
        command = ur - self._schedule.gain(q, co) @ (self.qr - q)  # (28): du = K e, u = u^r - du
        u = saturate(command, co.u_max)
        held = q.copy()
        qr = rk4_step(lambda x: reference_derivative(x, held, ur, co), self.qr, self.dt)
        if not (np.all(np.isfinite(qr)) and np.all(np.isfinite(u))):
            self.status = STATUS_NONFINITE_REFERENCE
            return np.zeros(4)
        clipped = np.abs(command) > co.u_max
        self.qr, self.ur = qr, ur
        self.region = self._schedule.region_of(q)
        self.saturated = int(sum(1 << j for j in range(4) if clipped[j]))
        self.samples += 1
        self.status = STATUS_OK
        return u
