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

from ..robot.errormodel import lpv_coordinates, lpv_scheduling
from ..robot.reference import feedforward, reference_derivative
from .design import Design, is_paper_model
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


def _reference_rates(x: np.ndarray, acc: np.ndarray) -> np.ndarray:
    """``(x', vx', y', vy', theta', omega')`` of the reference state ``x`` with velocity rates ``acc``."""
    return np.array([x[1], acc[0], x[3], acc[1], x[5], acc[2]])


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
        self._schedule = design.schedule
        # the paper's ring runs on its coefficients (23)-(26), (7)-(12); any other base on its BaseModel
        self._co = design.coefficients if is_paper_model(design.params) else None
        self._model = None if self._co is not None else design.model
        self._axes = None if self._model is None else list(lpv_coordinates(self._model))
        self.n_wheels = design.params.n_wheels
        self.u_max = design.params.u_max
        self.qr = np.zeros(6)
        self.ur = np.zeros(self.n_wheels)
        self.region = 0
        self.saturated = 0
        self.samples = 0
        self.status = STATUS_OK

    def init(self, qr0: np.ndarray) -> None:
        """Start the reference model at ``qr0`` (``omnilpv_init``)."""
        self.qr = np.array(qr0, dtype=float)
        self.ur = np.zeros(self.n_wheels)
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
            return np.zeros(self.n_wheels)
        held = q.copy()
        co, model = self._co, self._model
        if co is not None:
            ur = feedforward(q, dpd, ddpd, co)
            K = self._schedule.gain(q, co)

            def reference(x: np.ndarray) -> np.ndarray:
                return reference_derivative(x, held, ur, co)
        else:
            assert model is not None
            ur = model.feedforward(q, dpd, ddpd)
            th = lpv_scheduling(q, model)
            K = np.tensordot(
                self.design.box.coordinates(th[self._axes], clip=True),
                self._schedule.gains[self._schedule.region_of(q)],
                axes=1,
            )

            def reference(x: np.ndarray) -> np.ndarray:  # (7)-(12) of any base, scheduled on the held sample
                return _reference_rates(x, model.accelerations(held, x[[1, 3, 5]], ur))

        command = ur - K @ (self.qr - q)  # (28): du = K e, u = u^r - du
        u = saturate(command, self.u_max)
        qr = rk4_step(reference, self.qr, self.dt)
        if not (np.all(np.isfinite(qr)) and np.all(np.isfinite(u))):
            self.status = STATUS_NONFINITE_REFERENCE
            return np.zeros(self.n_wheels)
        clipped = np.abs(command) > self.u_max
        self.qr, self.ur = qr, ur
        self.region = self._schedule.region_of(q)
        self.saturated = int(sum(1 << j for j in range(self.n_wheels) if clipped[j]))
        self.samples += 1
        self.status = STATUS_OK
        return u
