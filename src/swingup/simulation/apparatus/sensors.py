"""What the controller measures: incremental encoders (quantisation, noise, delay), one model for every user.

:class:`EncoderModel` is the one implementation of the encoders. Its readings of a state ``x`` are,
for each encoder of the plant (:func:`swingup.models.families.encoders_of`: the cart pendulum's
joint encoders read a link's angle relative to the link below, its cart encoder ``x``; a plant of
no family has one encoder on each angle and position state):

* the measured difference ``z = x_i - x_ref`` (``x_ref`` the state it reads relative to, else 0)
  plus white noise ``w`` (before the quantiser), rounded to the nearest count ``q``:
  ``q * floor((z + w) / q + 1/2)`` (exact for ``q = 0``);
* the absolute reading: that of the reference encoder plus this one's, so a chain of joint encoders
  gives absolute angles as sums of quantised readings.

The model is a CasADi expression (:meth:`EncoderModel.measure`) inside the compiled loops, and
numbers come from the same expression compiled on its own (:meth:`EncoderModel.read`): the
apparatus, the simulated rig (:mod:`swingup.rig.server`) and the MuJoCo backend read their
encoders through it. One count of an angle encoder is ``2 pi / angle_counts``, of a position
encoder ``cart_resolution``; the noise of each by its kind (``angle_noise``, ``cart_noise``).

A delay of ``d`` samples (:func:`delay_line`) hands the controller the reading of ``t_{k-d}``.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ...codegen.steploop import StepLoop
from ...errors import ConfigError, ShapeError
from ...models.families import Encoder, encoders_of
from ...models.system import System
from .members import positive_or_none


@dataclass(frozen=True, init=False)
class Sensors:
    """What the controller measures, and how it gets the rates.

    Parameters
    ----------
    angle_counts : int, optional
        Counts per revolution of every angle encoder (the joints; ``None``: exact angles).
    cart_resolution : float, optional
        Length per count of every position encoder (the cart's, m; ``None``: exact positions).
    velocity : str or Estimator
        The velocity estimator: the name of a registered one (``"exact"``, ``"backward"``,
        ``"filtered"``, ``"kalman"``: :mod:`swingup.simulation.apparatus.estimators`) or a member.
    delay : int
        Measurement delay in samples (control periods).
    angle_noise, cart_noise : float
        Standard deviation of white noise added to each angle (rad) and position (m) reading before
        quantisation.
    estimator : Estimator, optional
        The estimator with its parameters (default: ``velocity`` with the keyword parameters).
    **options
        The estimator's parameters (``filter_tc`` of ``filtered``; ``kalman_accel_angle``,
        ``kalman_accel_cart``, ``kalman_tau`` of ``kalman``), read back as attributes
        (``sensors.filter_tc``).
    """

    angle_counts: int | None
    cart_resolution: float | None
    velocity: str
    delay: int
    angle_noise: float
    cart_noise: float
    estimator: Any = field(repr=False)

    def __init__(
        self,
        angle_counts: int | None = None,
        cart_resolution: float | None = None,
        velocity: Any = "exact",
        delay: int = 0,
        angle_noise: float = 0.0,
        cart_noise: float = 0.0,
        estimator: Any = None,
        **options: Any,
    ) -> None:
        from .estimators import Estimator, make_estimator

        if isinstance(velocity, Estimator):
            est = velocity.replace(**options) if options else velocity
        elif estimator is not None and isinstance(estimator, Estimator) and estimator.name == velocity:
            est = estimator.replace(**options) if options else estimator
        else:
            est = make_estimator(velocity, **options)
        if angle_counts is not None:
            if isinstance(angle_counts, bool) or int(angle_counts) != angle_counts or int(angle_counts) < 1:
                raise ConfigError(f"angle_counts must be a positive integer (counts per revolution), got {angle_counts}")
            angle_counts = int(angle_counts)
        if isinstance(delay, bool) or int(delay) != delay or delay < 0:
            raise ConfigError(f"delay is a whole number of samples >= 0, got {delay}")
        noise = {}
        for k, v in (("angle_noise", angle_noise), ("cart_noise", cart_noise)):
            v = float(v)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"{k} must be >= 0, got {v}")
            noise[k] = v
        set_ = object.__setattr__
        set_(self, "angle_counts", angle_counts)
        set_(self, "cart_resolution", positive_or_none(cart_resolution, "cart_resolution"))
        set_(self, "velocity", est.name)
        set_(self, "delay", int(delay))
        set_(self, "angle_noise", noise["angle_noise"])
        set_(self, "cart_noise", noise["cart_noise"])
        set_(self, "estimator", est)

    def __getattr__(self, name: str) -> Any:
        est = self.__dict__.get("estimator")
        if est is not None and not name.startswith("_") and hasattr(est, name):
            return getattr(est, name)
        raise AttributeError(f"{type(self).__name__!r} has no attribute {name!r} (the {self.__dict__.get('velocity')!r} estimator has none either)")

    @classmethod
    def paper_rig(cls, **kw: Any) -> Sensors:
        """Encoders of 2048 counts per revolution and 10 um per count, backward-difference rates."""
        base: dict[str, Any] = {"angle_counts": 2048, "cart_resolution": 10e-6, "velocity": "backward"}
        base.update(kw)
        return cls(**base)

    def replace(self, **changes: Any) -> Sensors:
        """A copy with some fields or estimator parameters changed; a new ``velocity`` starts from its defaults."""
        data: dict[str, Any] = {
            "angle_counts": self.angle_counts, "cart_resolution": self.cart_resolution, "velocity": self.velocity,
            "delay": self.delay, "angle_noise": self.angle_noise, "cart_noise": self.cart_noise,
        }
        if "velocity" not in changes or changes["velocity"] == self.velocity:
            data["velocity"] = self.estimator
        data.update(changes)
        return Sensors(**data)

    @property
    def angle_resolution(self) -> float:
        """One count of an angle encoder (rad); 0 for exact angles."""
        return 0.0 if self.angle_counts is None else 2.0 * math.pi / self.angle_counts

    @property
    def noisy(self) -> bool:
        """Whether there is measurement noise."""
        return self.angle_noise > 0 or self.cart_noise > 0

    def as_dict(self) -> dict[str, Any]:
        """A JSON-friendly copy: the fields and the estimator's parameters, flat."""
        from .members import member_fields

        out: dict[str, Any] = {
            "angle_counts": self.angle_counts, "cart_resolution": self.cart_resolution, "velocity": self.velocity,
            "delay": self.delay, "angle_noise": self.angle_noise, "cart_noise": self.cart_noise,
        }
        out.update({f.name: getattr(self.estimator, f.name) for f in member_fields(type(self.estimator))})
        return out


def quantise(z: Any, res: Any) -> Any:
    """``z`` rounded to the nearest multiple of ``res`` (unchanged where ``res`` is 0), in CasADi."""
    safe = ca.if_else(res > 0, res, 1.0)
    return ca.if_else(res > 0, safe * ca.floor(z / safe + 0.5), z)


class EncoderModel:
    """The encoders of a plant (see the module notes).

    Parameters
    ----------
    plant : System
    encoders : sequence of Encoder, optional
        Default: the plant's (:func:`~swingup.models.families.encoders_of`).

    Attributes
    ----------
    encoders : tuple of Encoder
    positions : tuple of int
        The state measured by each encoder.
    rates : tuple of int
        The rate state of each measured position (what the estimators estimate).
    references : tuple of int or None
        For each encoder, the index of the encoder it reads relative to.

    Raises
    ------
    ShapeError
        Encoders that do not fit the plant, a measured position without a rate state, or a state
        that is neither measured nor the rate of a measured one (the apparatus would have nothing
        to give the controller for it).
    """

    def __init__(self, plant: System, encoders: Sequence[Encoder] | None = None) -> None:
        self.plant = plant
        self.encoders = tuple(encoders_of(plant) if encoders is None else encoders)
        names = plant.state_names
        index = {e.state: j for j, e in enumerate(self.encoders)}
        pos, rates, refs = [], [], []
        for e in self.encoders:
            if e.state not in names:
                raise ShapeError(f"an encoder measures {e.state!r}, which is not a state of {plant.name!r}")
            r = plant.rate_index(e.state)
            if r is None:
                raise ShapeError(f"the apparatus estimates the rate of every measured position; {e.state!r} has no rate state")
            pos.append(names.index(e.state))
            rates.append(r)
            refs.append(None if e.relative_to is None else index[e.relative_to])
        covered = set(pos) | set(rates)
        missing = [names[i] for i in range(plant.n_states) if i not in covered]
        if missing:
            raise ShapeError(
                f"the apparatus measures positions and estimates their rates; the states {', '.join(map(repr, missing))} of "
                f"{plant.name!r} are neither (declare their kinds, rate_of, or the family's encoders)"
            )
        self.positions = tuple(pos)
        self.rates = tuple(rates)
        self.references = tuple(refs)
        self.kinds = tuple(plant.states[i].kind for i in pos)

    @property
    def n(self) -> int:
        """Number of encoders."""
        return len(self.encoders)

    def per_kind(self, angle: float, position: float) -> np.ndarray:
        """One value per encoder: ``angle`` for the angle encoders, ``position`` for the others."""
        return np.array([angle if k == "angle" else position for k in self.kinds], dtype=float)

    def resolutions(self, sensors: Sensors) -> np.ndarray:
        """One count of every encoder (0: exact)."""
        return self.per_kind(sensors.angle_resolution, sensors.cart_resolution or 0.0)

    def noise_std(self, sensors: Sensors) -> np.ndarray:
        """The standard deviation of every encoder's white noise."""
        return self.per_kind(sensors.angle_noise, sensors.cart_noise)

    def variances(self, sensors: Sensors) -> np.ndarray:
        """The variance of every raw reading: the rounding error ``q^2 / 12`` plus the noise's ``sigma^2``."""
        q = self.resolutions(sensors)
        sd = self.noise_std(sensors)
        return q * q / 12.0 + sd * sd

    def measure(self, x: Any, noise: Any, res: Any) -> Any:
        """The absolute readings of the state ``x`` (CasADi): quantised differences, summed back."""
        out: list[Any] = []
        for j, i in enumerate(self.positions):
            ref = self.references[j]
            if ref is None:
                out.append(quantise(x[i] + noise[j], res[j]))
            else:
                out.append(out[ref] + quantise(x[i] - x[self.positions[ref]] + noise[j], res[j]))
        return ca.vertcat(*out)

    def reader(self) -> StepLoop:
        """:meth:`measure` compiled to read rows of states in one call (built once per plant structure)."""
        key = "encoder_rows_" + "_".join(f"{e.state}.{e.relative_to or ''}" for e in self.encoders)
        name = f"encoder_rows_{self.plant.structure_key}_{hashlib.sha1(key.encode()).hexdigest()[:10]}"

        def build() -> StepLoop:
            s = ca.SX.sym("s")  # the loop's carried state, unused: every row is read on its own
            x = ca.SX.sym("x", self.plant.n_states)
            w = ca.SX.sym("noise", self.n)
            r = ca.SX.sym("res", self.n)
            return StepLoop(ca.Function(name, [s, x, w, r], [s, self.measure(x, w, r)], ["s", "x", "noise", "res"], ["s_next", "y"]))

        return self.plant.kernel(key, build)

    def read(self, x: Any, res: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        """The readings of one state ``(n,)`` or of rows of states ``(N, n)``, with ``noise`` of the same rows
        (numbers: :meth:`measure` compiled, :meth:`reader`)."""
        X = np.asarray(x, dtype=float)
        rows = np.atleast_2d(X)
        if rows.ndim != 2 or rows.shape[1] != self.plant.n_states:
            raise ShapeError(f"states of {self.plant.n_states} entries expected, got shape {X.shape}")
        N = rows.shape[0]
        W = np.zeros((N, self.n)) if noise is None else np.atleast_2d(np.asarray(noise, dtype=float))
        if W.shape != (N, self.n):
            raise ShapeError(f"noise of shape ({N}, {self.n}) expected, got {W.shape}")
        if N == 0:
            return np.zeros((0, self.n))
        _, _, outs = self.reader()(np.zeros(1), [rows, W, np.asarray(res, dtype=float)], N, record=False)
        return outs[0] if X.ndim == 2 else outs[0][0]


def delay_line(buffer: Any, slot: Any, delay: int) -> tuple[Any, Any]:
    """The delayed slot and the next buffer (CasADi): with ``delay = d`` the buffer holds the last ``d``
    slots, the oldest first; ``d = 0`` passes ``slot`` through."""
    if delay <= 0:
        return slot, buffer
    nb = int(slot.numel())
    return buffer[0:nb], ca.vertcat(buffer[nb:], slot)
