"""Model Exchange units of a co-simulation: an ME FMU integrated over every communication step.

``instance(name, cfg, log, time)`` instantiates a scenario's FMU: a ``cosim.fmi.Instance``
of its co-simulation interface, or a ``ModelExchange`` unit when the scenario gives it a
``solver`` (or the FMU offers Model Exchange only).

A ``ModelExchange`` unit steps through the stepping kernel like any unit: its call
table holds the FMU's own setters and getters (the kernel sets its inputs and gets its
outputs in continuous-time mode), and in place of fmi2DoStep / fmi3DoStep a ctypes
callback, ``step``, which integrates the FMU from t to t + h with its solver
(``[fmu.NAME] solver``), or for a fixed-step solver the kernel's C sub-stepper
(``kernel_stepper``):

- ``method = "rk4"`` or ``"euler"``: fixed sub-steps of at most ``step`` seconds (the
  communication step divided into equal sub-steps), bit-reproducible. A state event
  (an event indicator changing sign over a sub-step) is located by bisection of that
  sub-step to ``EVENT_TIME_TOLERANCE``; the unit goes on from just after it.
  By default (``ModelExchange.C_STEPPER``) the kernel makes these steps in C
  (``me_step`` in ``cosim/kernel/kernel.c``: the same FMU calls in the same order and
  the same arithmetic), and hands a step to the Python integrator, which makes it
  exactly as it makes every step, only where an event may be in it: a time event due
  by t + h, the inputs set at t moving an indicator across zero, an indicator
  changing sign over a sub-step (the FMU set back to t first), a call above Warning,
  or a completed step after which the FMU asks for Event Mode or the end. The
  results are bit-identical either way; the C path is the default because it is 36x
  faster on the Fig 10 loop (6.2 against 223 us per communication step,
  ``benchmarks/me_master.py``): the Python path spends its time in about 15 ctypes
  calls per RK4 sub-step.
- ``method = "cvode"``: CVode (BDF, dense Newton) from fmpy's bundled SUNDIALS
  (``fmpy.sundials.CVodeSolver``), with ``rtol``, ``atol`` (default ``rtol`` times the
  states' nominals) and ``max_step``; its root finding locates the state events. The
  inputs change at every communication point, so CVode restarts there and after every
  event.

Events as the FMI standard asks: after every completed step
``fmi2/fmi3CompletedIntegratorStep``; at a state event, a time event (the
``nextEventTime`` of the last event iteration), an event the FMU asks for, or when the
inputs set at a communication point moved an event indicator across zero: Event Mode,
``fmi2NewDiscreteStates`` / ``fmi3UpdateDiscreteStates`` until no new discrete states
are needed (at most ``MAX_EVENT_ITERATIONS``), Continuous-Time Mode, the states read
again. A failed integration (a CVode error, too many event iterations, a call above
Warning) makes the step return fmi2Error with the reason as the unit's last log line;
the FMU's terminateSimulation ends the run as an FMU that terminated.
"""
from __future__ import annotations

import ctypes
import math

from .fmi import Instance, c_double, c_size_t, interface_of
from .kernel import ME_AFTER, ME_FALLBACK, P_DOUBLE, TERMINATED, KMe

__all__ = ["EVENT_TIME_TOLERANCE", "MAX_EVENT_ITERATIONS", "SOLVERS", "IntegrationError", "ModelExchange",
           "instance"]

#: The solver methods of ``[fmu.NAME] solver``.
SOLVERS = ("rk4", "euler", "cvode")
#: Event iterations (fmi2NewDiscreteStates / fmi3UpdateDiscreteStates) allowed per event.
MAX_EVENT_ITERATIONS = 100
#: A fixed-step solver locates a state event within this time [s].
EVENT_TIME_TOLERANCE = 1e-10

#: The co-simulation step functions the callback stands in for (no argtypes needed:
#: the kernel calls them through these signatures).
DO_STEP2 = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)
_PB = ctypes.POINTER(ctypes.c_bool)
DO_STEP3 = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_bool,
                            _PB, _PB, _PB, ctypes.POINTER(ctypes.c_double))

OK, DISCARD, ERROR = 0, 2, 3


class IntegrationError(RuntimeError):
    """The integration of a communication step failed (one line)."""


def instance(name: str, cfg, log, time: float) -> Instance:
    """The instance of a scenario FMU: co-simulation, or a ``ModelExchange`` unit.

    Parameters
    ----------
    name : str
        The instance name.
    cfg : cosim.scenario.FMUConfig
        Its scenario entry (``path``, ``model_description``, ``solver``).
    log : cosim.fmi.Log
        The logger.
    time : float
        Start time [s].

    Returns
    -------
    cosim.fmi.Instance
        Instantiated.
    """
    interface = interface_of(cfg.model_description, cfg.solver is not None)
    if interface == "modelExchange":
        return ModelExchange(name, cfg.path, cfg.model_description, log, time, cfg.solver or {})
    return Instance(name, cfg.path, cfg.model_description, log, time)


def crossed(z0, z1) -> bool:
    """True when an event indicator changed sign from ``z0`` to ``z1``."""
    return any((a > 0.0) != (b > 0.0) for a, b in zip(z0, z1))


class _Model:
    """The integration's view of an ME instance: time, states, derivatives, indicators."""

    def __init__(self, inst: Instance, nx: int, nz: int):
        f = inst.me_calls()
        self.comp, self.nx, self.nz = inst.component, nx, nz
        self.n_x, self.n_z = c_size_t(nx), c_size_t(nz)
        self._set_time, self._set_x, self._get_x = f["set_time"], f["set_x"], f["get_x"]
        self._get_dx, self._get_z, self._nominals = f["get_dx"], f["get_z"], f["nominals"]
        self.buf_x, self.buf_dx, self.buf_z = (c_double * max(1, nx))(), (c_double * max(1, nx))(), \
            (c_double * max(1, nz))()

    def _ok(self, st: int, what: str) -> None:
        if st > 1:
            raise IntegrationError(f"{what} returned status {st}")

    def states(self) -> list[float]:
        self._ok(self._get_x(self.comp, self.buf_x, self.n_x), "GetContinuousStates")
        return list(self.buf_x[:self.nx])

    def nominals(self) -> list[float]:
        self._ok(self._nominals(self.comp, self.buf_x, self.n_x), "GetNominalsOfContinuousStates")
        return list(self.buf_x[:self.nx])

    def at(self, t: float, x=None) -> None:
        """Set the time, and the states unless ``x`` is None."""
        self._ok(self._set_time(self.comp, c_double(t)), "SetTime")
        if self.nx and x is not None:
            self.buf_x[:self.nx] = x
            self._ok(self._set_x(self.comp, self.buf_x, self.n_x), "SetContinuousStates")

    def derivatives(self, t: float, x) -> list[float]:
        self.at(t, x)
        self._ok(self._get_dx(self.comp, self.buf_dx, self.n_x), "GetDerivatives")
        return list(self.buf_dx[:self.nx])

    def indicators(self) -> list[float]:
        """The event indicators at the time and states set last."""
        if not self.nz:
            return []
        self._ok(self._get_z(self.comp, self.buf_z, self.n_z), "GetEventIndicators")
        return list(self.buf_z[:self.nz])


class FixedStep:
    """Classical RK4 or explicit Euler on equal sub-steps of at most ``step`` seconds,
    state events located by bisection of the sub-step where an indicator changed sign.

    Parameters
    ----------
    model : _Model
        The FMU.
    method : str
        "rk4" or "euler".
    step : float
        The longest sub-step [s].
    """

    def __init__(self, model: _Model, method: str, step: float):
        self.model, self.step, self.rk4 = model, step, method == "rk4"
        self.x: list[float] = []

    def reset(self, t: float) -> None:
        """Take the FMU's states as they are now (after initialization or an event)."""
        self.x = self.model.states()

    def _advance(self, t: float, x: list[float], h: float) -> list[float]:
        f = self.model.derivatives
        k1 = f(t, x)
        if not self.rk4:
            return [a + h * b for a, b in zip(x, k1)]
        k2 = f(t + 0.5 * h, [a + 0.5 * h * b for a, b in zip(x, k1)])
        k3 = f(t + 0.5 * h, [a + 0.5 * h * b for a, b in zip(x, k2)])
        k4 = f(t + h, [a + h * b for a, b in zip(x, k3)])
        return [a + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]

    def integrate(self, t: float, t_stop: float, z0: list[float]) -> tuple[float, bool]:
        """From t to t_stop, or to just after the first state event.

        Parameters
        ----------
        t, t_stop : float
            [s].
        z0 : list of float
            The event indicators at t.

        Returns
        -------
        (float, bool)
            The time reached (the FMU holds it and its states) and whether a state
            event ended the integration there.
        """
        m = self.model
        n = max(1, math.ceil((t_stop - t) / self.step - 1e-9))
        for i in range(n):
            t0 = t
            t1 = t_stop if i == n - 1 else t + (t_stop - t) / (n - i)
            x1 = self._advance(t0, self.x, t1 - t0)
            m.at(t1, x1)
            z1 = m.indicators()
            if crossed(z0, z1):
                t1, x1 = self._locate(t0, t1, z0)
                self.x = x1
                return t1, True
            self.x, t, z0 = x1, t1, z1
        return t, False

    def _locate(self, t0: float, t1: float, z0: list[float]) -> tuple[float, list[float]]:
        """Bisect the sub-step t0..t1 to the first time an indicator has changed sign;
        the FMU is left there."""
        lo, hi = 0.0, t1 - t0
        x_hi = None
        while x_hi is None or hi - lo > EVENT_TIME_TOLERANCE:
            mid = 0.5 * (lo + hi) if x_hi is not None else hi
            x_mid = self._advance(t0, self.x, mid)
            self.model.at(t0 + mid, x_mid)
            if crossed(z0, self.model.indicators()):
                hi, x_hi = mid, x_mid
            else:
                lo = mid
        self.model.at(t0 + hi, x_hi)
        return t0 + hi, x_hi


class CVode:
    """fmpy's CVode solver over the FMU, restarted at every communication point and event.

    Parameters
    ----------
    model : _Model
        The FMU.
    t0 : float
        Start time [s].
    rtol : float
        Relative tolerance.
    atol : float or None
        Absolute tolerance (None: ``rtol`` times each state's nominal).
    max_step : float
        The longest internal step [s].
    """

    def __init__(self, model: _Model, t0: float, rtol: float, atol: float | None, max_step: float):
        from fmpy.sundials import CVodeSolver

        self.model, self.rtol, self.atol = model, rtol, atol
        nx, nz = model.nx, model.nz
        self.t = t0
        self.solver = CVodeSolver(
            nx=nx, nz=nz, get_x=self._get_x, set_x=self._set_x, get_dx=self._get_dx, get_z=self._get_z,
            get_nominals=self._get_nominals, set_time=self._set_time, input=self, startTime=t0,
            maxStep=max_step, relativeTolerance=rtol, maxNumSteps=100000)

    def apply(self, t: float) -> None:
        """The inputs at t: held by the FMU between communication points (fmpy's input hook)."""

    def _set_time(self, t):
        self.t = t
        self.model._ok(self.model._set_time(self.model.comp, c_double(t)), "SetTime")

    def _get_x(self, p, n):
        self.model._ok(self.model._get_x(self.model.comp, p, c_size_t(n)), "GetContinuousStates")

    def _set_x(self, p, n):
        self.model._ok(self.model._set_x(self.model.comp, p, c_size_t(n)), "SetContinuousStates")

    def _get_dx(self, p, n):
        self.model._ok(self.model._get_dx(self.model.comp, p, c_size_t(n)), "GetDerivatives")

    def _get_z(self, p, n):
        self.model._ok(self.model._get_z(self.model.comp, p, c_size_t(n)), "GetEventIndicators")

    def _get_nominals(self, p, n):
        """The absolute tolerances divided by rtol (CVodeSolver multiplies them by rtol)."""
        if self.atol is None:
            self.model._ok(self.model._nominals(self.model.comp, p, c_size_t(n)), "GetNominalsOfContinuousStates")
        else:
            for i in range(n):
                p[i] = self.atol / self.rtol

    def reset(self, t: float) -> None:
        """Restart at t from the FMU's states (CVodeReInit)."""
        self.solver.reset(t)

    def integrate(self, t: float, t_stop: float, z0: list[float]) -> tuple[float, bool]:
        """From t to t_stop, or to the first state event CVode's root finding locates.

        Returns
        -------
        (float, bool)
            The time reached (the FMU holds it and its states) and whether a state
            event ended the integration there.
        """
        try:
            root, _, t_reached = self.solver.step(t, t_stop)
        except RuntimeError:
            code, _, _, msg = self.solver.error_info or (None, "", "", "failed")
            raise IntegrationError(f"CVode error {code}: {msg.strip()}") from None
        if not root:
            t_reached = t_stop
        self._set_time(t_reached)
        return t_reached, bool(root)


class ModelExchange(Instance):
    """A Model Exchange FMU as a unit of the co-simulation (see the module docstring).

    ``C_STEPPER`` (default True): the kernel steps a fixed-step unit in C
    (``kernel_stepper``); False: every step through the Python callback.

    Parameters
    ----------
    name, path, model_description, log, time
        As ``cosim.fmi.Instance``.
    solver : dict
        The validated ``[fmu.NAME] solver`` table: ``method`` and its settings
        (``step``; ``rtol``, ``atol``, ``max_step``).
    """

    #: The kernel steps a fixed-step (rk4, euler) unit by its C sub-stepper
    #: (benchmarks/me_master.py measures both ways).
    C_STEPPER = True

    def __init__(self, name, path, model_description, log, time, solver: dict):
        super().__init__(name, path, model_description, log, time, interface="modelExchange")
        self.settings = {"method": "cvode", **solver}
        self.ended: float | None = None  # the time the FMU asked to end the run
        self._kme = None  # the kernel's C sub-stepper of the unit (``kernel_stepper``)
        self._zc = None  # its event indicators, once sized
        self.next_time: float | None = None  # the next time event [s]
        self.z: list[float] = []
        self.solver = None
        if self.fmi_version == 2:
            self._callback = DO_STEP2(lambda comp, t, h, no_prior: self.step(t, h))
        else:
            self._callback = DO_STEP3(self._step3)

    def _step3(self, comp, t, h, no_prior, event, terminate, early, last):
        st = self.step(t, h)
        if self.ended is not None:
            terminate[0], last[0] = True, self.ended
            return OK
        return st

    def address(self, function: str) -> int:
        """The integrating callback for fmi2DoStep / fmi3DoStep, else the FMU's function.

        Parameters
        ----------
        function : str
            The function's name.

        Returns
        -------
        int
            Its address.
        """
        if function.endswith("DoStep"):
            return ctypes.cast(self._callback, ctypes.c_void_p).value
        return super().address(function)

    def exit_initialization_mode(self) -> int:
        """Exit initialization, the event iteration of Event Mode, Continuous-Time Mode;
        the solver set up from the initial states.

        Returns
        -------
        int
            The worst status (a failed event iteration is fmi2Error, logged).
        """
        st = super().exit_initialization_mode()
        if st > 1:
            return st
        nx, nz = self.sizes()
        self.model = _Model(self, nx, nz)
        self._size_c(nx, nz)
        try:
            self._iterate(self._time)
            s = self.settings
            if s["method"] == "cvode":
                self.solver = CVode(self.model, self._time, s.get("rtol", 1e-6), s.get("atol"),
                                    s.get("max_step", math.inf))
            else:
                self.solver = FixedStep(self.model, s["method"], s["step"])
            self.solver.reset(self._time)
        except IntegrationError as e:
            return self._failed(str(e))
        return st

    def _failed(self, reason: str) -> int:
        self.log.messages.append((self.name, "Error", reason))
        return ERROR

    def _iterate(self, t: float) -> None:
        """In Event Mode: update the discrete states until none is needed, then enter
        Continuous-Time Mode and take the states and indicators."""
        for _ in range(MAX_EVENT_ITERATIONS):
            st, info = self.update_discrete_states()
            if st > 1:
                fn = self.fn("NewDiscreteStates" if self.fmi_version == 2 else "UpdateDiscreteStates")
                raise IntegrationError(f"{fn} returned status {st}")
            if info["terminate"]:
                self.ended = t
                return
            if not info["again"]:
                break
        else:
            raise IntegrationError(f"no end of the event iteration in {MAX_EVENT_ITERATIONS} iterations")
        self.next_time = info["next_time"]
        st = self.enter_continuous_time_mode()
        if st > 1:
            raise IntegrationError(f"{self.fn('EnterContinuousTimeMode')} returned status {st}")
        self.z = self.model.indicators()

    def _event(self, t: float) -> None:
        st = self.enter_event_mode()
        if st > 1:
            raise IntegrationError(f"{self.fn('EnterEventMode')} returned status {st}")
        self._iterate(t)
        if self.ended is None:
            self.solver.reset(t)

    def step(self, t: float, h: float) -> int:
        """Integrate from t to t + h (the kernel's fmi2DoStep / fmi3DoStep of the unit).

        Parameters
        ----------
        t, h : float
            The communication point and step [s].

        Returns
        -------
        int
            OK; Discard when the FMU ended the run (``terminated``); Error when the
            integration failed (the reason logged).
        """
        try:
            return self._integrate(t, t + h)
        except IntegrationError as e:
            return self._failed(str(e))
        except Exception as e:  # a callback's own failure: never lost in ctypes
            return self._failed(f"{type(e).__name__}: {e}")

    def _integrate(self, t: float, t_end: float) -> int:
        m = self.model
        m.at(t)
        z = m.indicators()
        if crossed(self.z, z):  # the inputs set at t moved an indicator across zero
            self._event(t)
        else:
            self.z = z
            self.solver.reset(t)
        while t < t_end and self.ended is None:
            t_stop = t_end if self.next_time is None or self.next_time >= t_end else max(t, self.next_time)
            t, event = self.solver.integrate(t, t_stop, self.z)
            self._completed(t, event, *self.completed_integrator_step())
        return DISCARD if self.ended is not None and self.fmi_version == 2 else OK

    def _completed(self, t: float, event: bool, st: int, enter: bool, stop: bool) -> None:
        """After an integration to t and fmi2/fmi3CompletedIntegratorStep (its status,
        enterEventMode, terminateSimulation): the end of the run, an event, or the
        indicators taken."""
        if st > 1:
            raise IntegrationError(f"{self.fn('CompletedIntegratorStep')} returned status {st}")
        if stop:
            self.ended = t
        elif event or enter or (self.next_time is not None and t >= self.next_time):
            self._event(t)
        else:
            self.z = self.model.indicators()

    def _after_c(self, t: float, st: int, enter: int, stop: int) -> int:
        """The kernel's C sub-stepper completed a step to t and CompletedIntegratorStep
        asked for Event Mode or the end (or failed): what ``step`` does then."""
        try:
            self._completed(t, False, st, bool(enter), bool(stop))
        except IntegrationError as e:
            return self._failed(str(e))
        except Exception as e:  # a callback's own failure: never lost in ctypes
            return self._failed(f"{type(e).__name__}: {e}")
        return self._status_c()

    def _step_c(self, t: float, h: float) -> int:
        """The kernel's C sub-stepper hands the whole step to ``step``."""
        return self._status_c(self.step(t, h))

    def _status_c(self, st: int = OK) -> int:
        """The status of a step for the kernel: an FMI 3.0 unit that ended the run is
        ``TERMINATED`` (the time in the ``KMe``), FMI 2.0 Discard."""
        if self.ended is None:
            return st
        if self.fmi_version == 2:
            return DISCARD
        self._kme.ended = self.ended
        return TERMINATED

    @property
    def z(self) -> list[float]:
        """The event indicators after the last step (held in the ``KMe`` when the kernel
        steps the unit in C)."""
        return self._z if self._zc is None else list(self._zc[:self._kme.nz])

    @z.setter
    def z(self, value: list[float]) -> None:
        self._z = value
        if self._zc is not None:
            self._zc[:len(value)] = value

    @property
    def next_time(self) -> float | None:
        """The next time event [s], None for none."""
        return self._next_time

    @next_time.setter
    def next_time(self, value: float | None) -> None:
        self._next_time = value
        if self._kme is not None:
            self._kme.next_time = math.inf if value is None else value

    def kernel_stepper(self) -> int | None:
        """The address of the ``KMe`` through which the kernel steps this unit in C
        (fixed-step methods when ``C_STEPPER``), else None (the kernel calls ``address``'s
        DoStep callback).

        Returns
        -------
        int or None
            The ``kme``'s address.
        """
        method = self.settings["method"]
        if not self.C_STEPPER or method == "cvode":
            return None
        if self._kme is None:
            f = self.me_calls()
            addr = [ctypes.cast(f[k], ctypes.c_void_p).value
                    for k in ("set_time", "set_x", "get_x", "get_dx", "get_z", "completed")]
            fallback, after = ME_FALLBACK(self._step_c), ME_AFTER(self._after_c)
            self._keep_c = [fallback, after]
            self._kme = KMe(self.component.value, int(self.fmi_version == 3), int(method == "rk4"),
                            self.settings["step"], 0, 0, math.inf, math.nan, None, None, *addr,
                            ctypes.cast(fallback, ctypes.c_void_p).value, ctypes.cast(after, ctypes.c_void_p).value)
        return ctypes.addressof(self._kme)

    def _size_c(self, nx: int, nz: int) -> None:
        """The ``KMe``'s sizes and buffers, once they are known (after initialization)."""
        if self._kme is None:
            return
        work, zbuf = (c_double * max(1, 7 * nx + 2 * nz))(), (c_double * max(1, nz))()
        self._keep_c.append(work)
        self._zc = zbuf
        k = self._kme
        k.nx, k.nz, k.work, k.z = nx, nz, ctypes.cast(work, P_DOUBLE), ctypes.cast(zbuf, P_DOUBLE)
        self.z, self.next_time = self._z, self._next_time

    def terminated(self) -> tuple[bool, float | None]:
        """After a Discard of ``step``: the FMU asked to end the run, and when.

        Returns
        -------
        (bool, float or None)
            True and the time [s] when the FMU's terminateSimulation ended the run.
        """
        return (True, self.ended) if self.ended is not None else (False, None)
