"""The cascaded fuzzy power model of Section 3.2, Eqs. (13)-(17).

Subsystem 1 maps the present velocities ``[v_v, v_h]`` to the power needed now
(Eq. (13)); its error against the measured power, Eq. (14), smoothed by a moving
average, Eq. (15), tells how far today's vehicle is from the trained one. Subsystem 2
maps ``[v_v, v_h, e_p]`` of each future mission segment to the power it will need
(Eq. (16)), and the energy still required is the sum of power times duration, Eq. (17).

Both subsystems are T-S systems whose premises are fuzzy C-means clusters: the
membership of an input is Eq. (5) for the stored centres and exponent, and the output is
Eq. (2) (memberships sum to one).

Velocities are NED: ``v_v_mps`` is positive DOWN; climbing has ``v_v_mps < 0``.

Beyond the paper, the vehicle's mass (:class:`MassModel`): the subsystems are trained on
the power normalised to the empty vehicle, ``P / f(payload)``, and predict
``f(payload) x subsystem(v, e_p / f)``, with ``f = ((m_0 + payload) / m_0)^1.5``. Momentum
theory gives the induced power at hover ``P_ind = (m g)^1.5 / sqrt(2 rho A)``, and a
fixed-pitch rotor's profile power grows with thrust the same way (``T ~ Omega^2``,
``P_0 ~ Omega^3``), so the rotor power scales as ``m^1.5``; the avionics do not, and in fast
forward flight the parasitic power does not depend on the mass, which makes the form a
little pessimistic for heavier payloads than trained.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.core.fcm import fcm_memberships
from app.core.fuzzy import rule_outputs, ts_output

FloatArray = NDArray[np.float64]

INPUT_NAMES = ("v_v_mps", "v_h_mps", "v_h_sq_m2ps2", "e_p_w")
"""Inputs a subsystem may use: the paper's ``v_v, v_h`` (and ``e_p`` for subsystem 2),
and ``v_h^2`` for the linear model (``train-power --model linear``)."""


def input_matrix(
    inputs: tuple[str, ...], v_v_mps: ArrayLike, v_h_mps: ArrayLike, e_p_w: ArrayLike = 0.0
) -> FloatArray:
    """Columns named by ``inputs`` (see :data:`INPUT_NAMES`), shape (N, len(inputs))."""
    vv, vh, ep = np.broadcast_arrays(
        np.asarray(v_v_mps, dtype=float), np.asarray(v_h_mps, dtype=float),
        np.asarray(e_p_w, dtype=float),
    )  # fmt: skip
    vv, vh, ep = vv.ravel(), vh.ravel(), ep.ravel()
    cols = {"v_v_mps": vv, "v_h_mps": vh, "v_h_sq_m2ps2": vh * vh, "e_p_w": ep}
    return np.column_stack([cols[name] for name in inputs])


@dataclass(frozen=True, eq=False)
class FuzzySubsystem:
    """One T-S subsystem with FCM premises.

    Attributes
    ----------
    centers : ndarray, shape (M, n)
        Cluster centres in raw input units (ERRATA 5: no scaling, as in the paper).
    m : float
        FCM weighting exponent used in Eq. (5).
    consequents : ndarray, shape (M, n + 1)
        Rows ``[a_1 ... a_n, b]``.
    inputs : tuple of str
        Input names, for example ``("v_v_mps", "v_h_mps")``.
    """

    centers: FloatArray
    m: float
    consequents: FloatArray
    inputs: tuple[str, ...]

    def __post_init__(self) -> None:
        c = np.atleast_2d(np.asarray(self.centers, dtype=float))
        theta = np.atleast_2d(np.asarray(self.consequents, dtype=float))
        object.__setattr__(self, "centers", c)
        object.__setattr__(self, "consequents", theta)
        object.__setattr__(self, "inputs", tuple(self.inputs))
        n = len(self.inputs)
        if c.shape[1] != n or theta.shape != (c.shape[0], n + 1):
            raise ValueError(
                f"subsystem with inputs {self.inputs}: centres {c.shape} and consequents "
                f"{theta.shape} do not match (expected (M, {n}) and (M, {n + 1}))"
            )
        if not self.m > 1.0:
            raise ValueError(f"FCM exponent m must be > 1, got {self.m}")
        unknown = [name for name in self.inputs if name not in INPUT_NAMES]
        if unknown:
            raise ValueError(f"unknown subsystem input(s) {unknown}; known: {INPUT_NAMES}")

    @property
    def n_clusters(self) -> int:
        return int(self.centers.shape[0])

    def predict(self, x: ArrayLike) -> FloatArray:
        """Output power in W, Eq. (2) with memberships of Eq. (5).

        Parameters
        ----------
        x : array_like, shape (N, n)

        Returns
        -------
        ndarray, shape (N,)
        """
        xs = np.atleast_2d(np.asarray(x, dtype=float))
        u = fcm_memberships(xs, self.centers, self.m)
        return ts_output(u, rule_outputs(xs, self.consequents))

    def to_dict(self) -> dict[str, Any]:
        return {
            "inputs": list(self.inputs),
            "clusters": self.n_clusters,
            "fcm_exponent_m": float(self.m),
            "centers": self.centers.tolist(),
            "consequents": self.consequents.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FuzzySubsystem:
        return cls(
            centers=np.asarray(data["centers"], dtype=float),
            m=float(data["fcm_exponent_m"]),
            consequents=np.asarray(data["consequents"], dtype=float),
            inputs=tuple(data["inputs"]),
        )


def moving_average(e_p_w: ArrayLike, window: int) -> FloatArray:
    """Trailing moving average of the power error, Eq. (15).

    ``e~_p[k] = (1/j) sum_{i=k-j+1..k} e_p[i]``; for the first ``j - 1`` samples the mean
    is over the samples available so far, so the output has the input's length and no
    start-up transient of zeros.

    Parameters
    ----------
    e_p_w : array_like, shape (N,)
    window : int, >= 1 (the paper's j)
    """
    e = np.asarray(e_p_w, dtype=float).ravel()
    if window < 1:
        raise ValueError(f"moving-average window must be >= 1, got {window}")
    c = np.concatenate([[0.0], np.cumsum(e)])
    k = np.arange(1, e.size + 1)
    lo = np.maximum(k - window, 0)
    return (c[k] - c[lo]) / (k - lo)


MASS_EXPONENT = 1.5
"""Power ~ mass^1.5 at hover (momentum theory; fixed-pitch rotor profile power alike)."""
MASS_EXPONENT_RANGE = (1.0, 2.0)
"""Physical bounds of the exponent beyond the trained payloads: 1 (power proportional to
weight) to 2 (induced power in fast forward flight, ~ T^2 / (2 rho A V)); half their spread
widens the band of a payload outside the trained ones."""


@dataclass(frozen=True)
class MassModel:
    """How the power scales with the payload (see the module docstring).

    Attributes
    ----------
    vehicle_mass_kg : float
        Take-off mass without payload, m_0 (kg).
    trained_payloads_kg : tuple of float
        Payloads of the training flights (kg).
    exponent : float
    """

    vehicle_mass_kg: float
    trained_payloads_kg: tuple[float, ...] = ()
    exponent: float = MASS_EXPONENT

    def __post_init__(self) -> None:
        if not (np.isfinite(self.vehicle_mass_kg) and self.vehicle_mass_kg > 0):
            raise ValueError(f"vehicle mass must be > 0 kg, got {self.vehicle_mass_kg!r}")
        if not (np.isfinite(self.exponent) and self.exponent > 0):
            raise ValueError(f"mass exponent must be > 0, got {self.exponent!r}")
        payloads = tuple(sorted({float(p) for p in self.trained_payloads_kg}))
        if any(not (np.isfinite(p) and p >= 0) for p in payloads):
            raise ValueError(f"trained payloads must be >= 0 kg, got {payloads}")
        object.__setattr__(self, "trained_payloads_kg", payloads)

    def factor(self, payload_kg: float, exponent: float | None = None) -> float:
        """``((m_0 + payload) / m_0)^k``: the power at that payload over the empty vehicle's."""
        k = self.exponent if exponent is None else exponent
        return float(((self.vehicle_mass_kg + payload_kg) / self.vehicle_mass_kg) ** k)

    def outside_kg(self, payload_kg: float) -> float:
        """How far ``payload_kg`` lies outside the trained payloads (0 inside or at them)."""
        if not self.trained_payloads_kg:
            return float(payload_kg)
        lo, hi = self.trained_payloads_kg[0], self.trained_payloads_kg[-1]
        return float(max(lo - payload_kg, payload_kg - hi, 0.0))

    def extrapolation_share(self, payload_kg: float) -> float:
        """Half the spread of the power ratio to the nearest trained payload over the
        exponent's physical range (:data:`MASS_EXPONENT_RANGE`); 0 inside the trained ones."""
        if self.outside_kg(payload_kg) <= 0.0:
            return 0.0
        trained = self.trained_payloads_kg or (0.0,)
        nearest = min(trained, key=lambda p: abs(p - payload_kg))
        ratio = (self.vehicle_mass_kg + payload_kg) / (self.vehicle_mass_kg + nearest)
        lo, hi = (ratio**k for k in MASS_EXPONENT_RANGE)
        return float(abs(hi - lo) / 2.0)

    @property
    def default_payload_kg(self) -> float:
        """The heaviest trained payload: the pessimistic guess when none is given."""
        return self.trained_payloads_kg[-1] if self.trained_payloads_kg else 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "form": "P = ((m0 + payload) / m0)^exponent x P_empty",
            "vehicle_mass_kg": float(self.vehicle_mass_kg),
            "exponent": float(self.exponent),
            "trained_payloads_kg": list(self.trained_payloads_kg),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MassModel:
        return cls(
            vehicle_mass_kg=float(data["vehicle_mass_kg"]),
            trained_payloads_kg=tuple(float(p) for p in data.get("trained_payloads_kg", ())),
            exponent=float(data.get("exponent", MASS_EXPONENT)),
        )


@dataclass(frozen=True, eq=False)
class PowerModel:
    """The two cascaded subsystems and what is known about their accuracy.

    Attributes
    ----------
    subsystem1 : FuzzySubsystem
        Inputs ``(v_v_mps, v_h_mps)``, Eq. (13).
    subsystem2 : FuzzySubsystem
        Inputs ``(v_v_mps, v_h_mps, e_p_w)``, Eq. (16).
    maf_window : int
        Samples j of the moving average, Eq. (15).
    sample_period_s : float
        Sample period the model was trained at (the MAF window is ``maf_window`` times it).
    validation : dict
        Error statistics of subsystem 2 on held-out data, in W: ``mean_abs_error_w``,
        ``max_abs_error_w``, ``rmse_w``, ``bias_w`` (measured minus predicted),
        ``residual_std_w``, ``n_samples``; subsystem 1 likewise under ``subsystem1``.
        Empty for a published model with no data.
    training : dict
        How it was trained (PSO settings, seed, chosen M and m, costs, timings, data).
    mass : MassModel, optional
        The subsystems predict the empty vehicle's power, scaled by ``mass.factor``; None:
        they predict the power of the flights they were trained on, whatever they carried.
    payload_kg : float
        The payload the predictions are for (:meth:`for_payload`; not stored). A model
        loaded with a mass model predicts for the heaviest payload it was trained on until
        told otherwise (:meth:`MassModel.default_payload_kg`): a payload nobody gave is taken
        on the pessimistic side.
    """

    subsystem1: FuzzySubsystem
    subsystem2: FuzzySubsystem
    maf_window: int = 10
    sample_period_s: float = 0.1
    validation: dict[str, Any] = field(default_factory=dict)
    training: dict[str, Any] = field(default_factory=dict)
    mass: MassModel | None = None
    payload_kg: float = 0.0

    @property
    def mass_factor(self) -> float:
        """Power at :attr:`payload_kg` over the subsystems' own (1 without a mass model)."""
        return 1.0 if self.mass is None else self.mass.factor(self.payload_kg)

    def for_payload(self, payload_kg: float) -> PowerModel:
        """The same model predicting for ``payload_kg`` (kg, >= 0)."""
        if not (np.isfinite(payload_kg) and payload_kg >= 0):
            raise ValueError(f"payload must be >= 0 kg, got {payload_kg!r}")
        return replace(self, payload_kg=float(payload_kg))

    def power_now_w(self, v_v_mps: ArrayLike, v_h_mps: ArrayLike) -> FloatArray:
        """Subsystem 1, Eq. (13): power for the present velocities, shape (N,)."""
        p = self.subsystem1.predict(input_matrix(self.subsystem1.inputs, v_v_mps, v_h_mps))
        f = self.mass_factor
        return p if f == 1.0 else p * f

    def power_ahead_w(
        self, v_v_mps: ArrayLike, v_h_mps: ArrayLike, e_p_w: ArrayLike = 0.0
    ) -> FloatArray:
        """Subsystem 2, Eq. (16): power of future segments given the smoothed error.

        With a mass model the error is brought to the empty vehicle's scale (``e_p / f``)
        and the output back to the payload's (``x f``)."""
        f = self.mass_factor
        if f == 1.0:
            return self.subsystem2.predict(
                input_matrix(self.subsystem2.inputs, v_v_mps, v_h_mps, e_p_w)
            )
        e = np.asarray(e_p_w, dtype=float) / f
        return f * self.subsystem2.predict(
            input_matrix(self.subsystem2.inputs, v_v_mps, v_h_mps, e)
        )

    def energy_required_j(
        self,
        v_v_mps: ArrayLike,
        v_h_mps: ArrayLike,
        duration_s: ArrayLike,
        e_p_w: float = 0.0,
    ) -> float:
        """Energy to fly the segments, Eq. (17): ``E_R = sum_i P_m,i T_i`` in J.

        Before take-off there is no measured power, so ``e_p_w = 0``.
        """
        t = np.asarray(duration_s, dtype=float).ravel()
        if np.any(t < 0):
            raise ValueError("segment durations must be non-negative")
        return float(np.sum(self.power_ahead_w(v_v_mps, v_h_mps, e_p_w) * t))

    def to_dict(self) -> dict[str, Any]:
        out = {
            "kind": "flightmargin.power_model/1",
            "subsystem1": self.subsystem1.to_dict(),
            "subsystem2": self.subsystem2.to_dict(),
            "maf_window": int(self.maf_window),
            "sample_period_s": float(self.sample_period_s),
            "validation": self.validation,
            "training": self.training,
        }
        if self.mass is not None:
            out["mass_model"] = self.mass.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PowerModel:
        mass_doc = data.get("mass_model")
        mass = None if mass_doc is None else MassModel.from_dict(mass_doc)
        return cls(
            subsystem1=FuzzySubsystem.from_dict(data["subsystem1"]),
            subsystem2=FuzzySubsystem.from_dict(data["subsystem2"]),
            maf_window=int(data.get("maf_window", 10)),
            sample_period_s=float(data.get("sample_period_s", 0.1)),
            validation=dict(data.get("validation", {})),
            training=dict(data.get("training", {})),
            mass=mass,
            payload_kg=0.0 if mass is None else mass.default_payload_kg,
        )


@dataclass(frozen=True, eq=False)
class EnergyToEnd:
    """E^_R of Eq. (17) over "the rest of the flight" from many start samples, in O(N G).

    Replaying a flight with its own velocities asks, at each of W waypoints, for
    ``sum_{i >= k} P2(v_i, e~_p(k)) dt_i``; evaluated directly that is O(W N), quadratic
    in the record's length. Subsystem 2 is smooth in its e~_p input, so the suffix sums
    are computed on a grid of G error values (:meth:`build`: G passes over the N
    samples) and interpolated in e~_p by a cubic through the 4 nearest grid values
    (error O(h^4) in the grid step h). Values outside the grid return None (the caller
    evaluates them directly).

    Attributes
    ----------
    start_index : ndarray of int, shape (W,)
    grid_w : ndarray, shape (G,)
    suffix_j : ndarray, shape (G, W)
        Energy from each start to the end for each grid value of e~_p.
    """

    start_index: NDArray[np.int64]
    grid_w: FloatArray
    suffix_j: FloatArray

    @classmethod
    def build(
        cls,
        model: PowerModel,
        v_v_mps: ArrayLike,
        v_h_mps: ArrayLike,
        duration_s: ArrayLike,
        start_index: ArrayLike,
        e_p_range_w: tuple[float, float],
        n_grid: int = 257,
    ) -> EnergyToEnd:
        """Suffix sums for segments ``i`` (shape (S,)) from each ``start_index``."""
        vv = np.asarray(v_v_mps, dtype=float).ravel()
        vh = np.asarray(v_h_mps, dtype=float).ravel()
        t = np.asarray(duration_s, dtype=float).ravel()
        starts = np.asarray(start_index, dtype=np.int64).ravel()
        lo, hi = e_p_range_w
        pad = max(1.0, 0.05 * (hi - lo))
        grid = np.linspace(lo - pad, hi + pad, n_grid)
        suffix = np.empty((n_grid, starts.size))
        for g, e in enumerate(grid):  # G passes, each O(S)
            energy = model.power_ahead_w(vv, vh, e) * t
            tail = np.concatenate([np.cumsum(energy[::-1])[::-1], [0.0]])
            suffix[g] = tail[np.minimum(starts, t.size)]
        return cls(start_index=starts, grid_w=grid, suffix_j=suffix)

    def energy_j(self, which: int, e_p_w: float) -> float | None:
        """E^_R from start number ``which`` at error ``e_p_w``; None outside the grid."""
        grid = self.grid_w
        if not grid[0] <= e_p_w <= grid[-1]:
            return None
        j = int(np.clip(np.searchsorted(grid, e_p_w) - 2, 0, grid.size - 4))
        xs, ys = grid[j : j + 4], self.suffix_j[j : j + 4, which]
        total = 0.0
        for a in range(4):  # Lagrange cubic through 4 grid points
            w = 1.0
            for b in range(4):
                if b != a:
                    w *= (e_p_w - xs[b]) / (xs[a] - xs[b])
            total += w * ys[a]
        return float(total)
