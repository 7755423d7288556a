"""Diagonal controller gains, and presets from natural frequency and damping ratio."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..core._pytree import pytree_dataclass, set_field
from ..core._validate import positive_array
from .system import FORCE_SCHEMES, check_scheme, paper_system

DAMPING_CASES = {"overdamped": 3.0, "critical": 1.0, "underdamped": 0.2}
#: The leader loop of every preset: assumed (omega [rad/s], zeta) (model.md, section 5).
LEADER_PRESET = (10.0, 1.0)
#: Assumed follower natural frequencies [rad/s] of the presets, force and position schemes.
FORCE_OMEGA = 50.0
POSITION_OMEGA = 20.0


#: What a run folder's gains file records beside the gains: the scheme they were tuned or
#: chosen for, and a fingerprint of the system and scenario (:func:`dajax.core.storage.gains_record`).
GAINS_RECORD = ("scheme", "fingerprint")


@pytree_dataclass
class Gains:
    """Diagonals of the four gain matrices, each shape (3,), all > 0.

    K_pb [1/s^2], K_db [1/s]: the leader's computed-torque PD (eq. 10).
    K_pf [1/s^2], K_df [1/s]: the follower's force PD (eq. 18) in the force schemes;
    in the position schemes they are the paper's K_fp [m/N s^2] and K_fd [m/N s] (eq. 20).
    """

    K_pb: jax.Array
    K_db: jax.Array
    K_pf: jax.Array
    K_df: jax.Array

    def __post_init__(self):
        for name in ("K_pb", "K_db", "K_pf", "K_df"):
            set_field(self, name, positive_array(f"Gains.{name}", getattr(self, name), (3,)))

    @classmethod
    def from_damping(cls, leader, follower, *, scheme: str | None = None, K_pp=None) -> Gains:
        """Gains from ``(omega [rad/s], zeta)`` pairs for each loop (scalars or shape (3,)).

        Each loop ``s^2 + k_d s + k_p`` gets ``k_p = omega^2`` and ``k_d = 2 zeta omega``.
        In the position schemes the follower loop is ``K_fp K_pp`` and ``K_fd K_pp``, so
        ``K_pp`` (shape (3,)) is needed; it defaults to :func:`paper_system` for ``scheme``.
        ``scheme`` is required (the same pair means gains a factor ``K_pp`` apart in the two
        kinds of scheme). Raises ``ValueError`` without it, and naming the loop ("leader",
        "follower") for a bad pair.
        """
        if scheme is None:
            raise ValueError(
                "Gains.from_damping needs scheme=: the follower's gains for a damping pair "
                "differ by the factor K_pp between the force schemes and the position schemes "
                "(scheme='force_position', 'position_position', ...)"
            )
        checked = []
        for loop, pair in (("leader", leader), ("follower", follower)):
            is_pair = (isinstance(pair, tuple | list) and len(pair) == 2) or (
                isinstance(pair, np.ndarray | jax.Array) and pair.shape[:1] == (2,)
            )
            if not is_pair:
                raise ValueError(f"{loop} must be a pair (omega, zeta), got {pair!r}")
            for n, v in zip(("omega", "zeta"), pair):
                arr = positive_array(f"{loop} {n}", v, np.shape(v))
                if arr.shape not in ((), (3,)):
                    raise ValueError(
                        f"{loop} {n} must have shape () or (3,), got shape {arr.shape}: {v!r}"
                    )
                checked.append(arr)
        return cls(**damping_fields(*checked, scheme=scheme, K_pp=K_pp))

    @classmethod
    def batch(cls, K_pb, K_db, K_pf, K_df) -> Gains:
        """B gain sets in one Gains whose leaves have shape (B, 3) (for sweeps).

        Raises ``ValueError`` naming the first gain set with a non-finite or non-positive entry.
        """
        fields = dict(K_pb=K_pb, K_db=K_db, K_pf=K_pf, K_df=K_df)
        for name, value in fields.items():
            value = np.asarray(value)
            if value.ndim != 2 or value.shape[1] != 3 or value.shape[0] == 0:
                raise ValueError(
                    f"batched Gains.{name} must have shape (B, 3) with B >= 1, "
                    f"got shape {value.shape}"
                )
            bad = ~(np.isfinite(value) & (value > 0))
            if bad.any():
                i = int(np.argwhere(bad)[0, 0])
                raise ValueError(
                    f"Gains.{name} must be finite and > 0; gain set {i} has {value[i].tolist()}"
                )
        sizes = {name: np.shape(value)[0] for name, value in fields.items()}
        if len(set(sizes.values())) > 1:
            # (the size most fields share is taken as meant; if all differ, all are named)
            counts = {b: list(sizes.values()).count(b) for b in set(sizes.values())}
            common = max(counts, key=lambda b: (counts[b], -b))
            all_differ = max(counts.values()) == 1
            odd = sizes if all_differ else {n: b for n, b in sizes.items() if b != common}
            raise ValueError(
                "batched Gains need the same number of gain sets in every field: "
                + ", ".join(f"{n} has {b}" for n, b in odd.items())
                + (f", the others {common}" if len(odd) < len(sizes) else "")
            )
        gains = object.__new__(cls)  # leaves of shape (B, 3): bypass the (3,) check
        for name, value in fields.items():
            set_field(gains, name, jnp.asarray(value))
        return gains

    def to_dict(self) -> dict[str, list[float]]:
        """Plain lists, for JSON."""
        return {k: [float(v) for v in getattr(self, k)] for k in ("K_pb", "K_db", "K_pf", "K_df")}

    @classmethod
    def from_dict(cls, data: dict) -> Gains:
        """Inverse of :meth:`to_dict`; raises ``ValueError`` on missing or extra keys. The
        record a gains file of a run folder adds (:data:`GAINS_RECORD`) is ignored."""
        keys = {"K_pb", "K_db", "K_pf", "K_df"}
        if not isinstance(data, dict) or set(data) - set(GAINS_RECORD) != keys:
            got = sorted(data, key=str) if isinstance(data, dict) else type(data).__name__
            raise ValueError(f"gains need exactly the keys {sorted(keys)}, got {got}")
        return cls(**{k: data[k] for k in sorted(keys)})


def check_gain_set(gains, name: str = "gains", hint: str = "") -> Gains:
    """Return ``gains`` if it is one :class:`Gains` set (every leaf of shape (3,)), else raise
    ``ValueError`` naming ``name`` (``hint``: what to do with a batch instead)."""
    if not isinstance(gains, Gains):
        raise ValueError(f"{name} must be a Gains, got {type(gains).__name__}")
    shapes = sorted({tuple(np.shape(g)) for g in jax.tree_util.tree_leaves(gains)})
    if shapes != [(3,)]:
        raise ValueError(
            f"{name} must be one gain set (leaves of shape (3,)), got shapes {shapes}"
            + (f"; {hint}" if hint else "")
        )
    return gains


def damping_fields(
    leader_omega,
    leader_zeta,
    follower_omega,
    follower_zeta,
    *,
    scheme: str = "force_position",
    K_pp=None,
) -> dict[str, jax.Array]:
    """The four gain diagonals from (omega, zeta) of each loop, broadcast to a trailing axis
    of 3: ``k_p = omega^2``, ``k_d = 2 zeta omega``, and the follower's gains divided by
    ``K_pp`` in the position schemes (default: :func:`paper_system`'s for ``scheme``).
    Inputs of shape () or (3,) give (3,); shape (B, 1) gives (B, 3). No value checks."""
    check_scheme(scheme)
    K = jnp.ones(3)
    if scheme not in FORCE_SCHEMES:
        K = paper_system(scheme).K_pp if K_pp is None else positive_array("K_pp", K_pp, (3,))

    def loop(omega, zeta):
        omega, zeta = jnp.asarray(omega), jnp.asarray(zeta)
        shape = jnp.broadcast_shapes(omega.shape, zeta.shape, (3,))
        return jnp.broadcast_to(omega**2, shape), jnp.broadcast_to(2.0 * zeta * omega, shape)

    kp_b, kd_b = loop(leader_omega, leader_zeta)
    kp_f, kd_f = loop(follower_omega, follower_zeta)
    return dict(K_pb=kp_b, K_db=kd_b, K_pf=kp_f / K, K_df=kd_f / K)


def implied_damping(gains: Gains, scheme: str = "force_position", K_pp=None) -> dict:
    """Per axis, the (omega [rad/s], zeta [-]) of each loop that ``gains`` imply: the inverse
    of :func:`damping_fields` (``omega = sqrt(k_p)``, ``zeta = k_d / (2 omega)``, the follower's
    gains times ``K_pp`` in the position schemes). Keys ``leader_omega``, ``leader_zeta``,
    ``follower_omega``, ``follower_zeta``; NumPy arrays shaped like the gains' leaves."""
    check_scheme(scheme)
    K = np.ones(3)
    if scheme not in FORCE_SCHEMES:
        K = np.asarray(paper_system(scheme).K_pp if K_pp is None else K_pp, float)

    def loop(kp, kd):
        omega = np.sqrt(np.asarray(kp, float))
        return omega, np.asarray(kd, float) / (2.0 * omega)

    w_b, z_b = loop(gains.K_pb, gains.K_db)
    w_f, z_f = loop(np.asarray(gains.K_pf) * K, np.asarray(gains.K_df) * K)
    return dict(leader_omega=w_b, leader_zeta=z_b, follower_omega=w_f, follower_zeta=z_f)


def paper_gains(case: str, scheme: str = "force_position", K_pp=None) -> Gains:
    """The assumed preset for ``case`` in {"overdamped", "critical", "underdamped"}: its
    (omega, zeta) pairs, for a cell of contact stiffness ``K_pp`` (N/m, N/m, N m/rad; default
    the paper's, :func:`paper_system`), which sets the follower's gains in the position
    schemes."""
    if case not in DAMPING_CASES:
        raise ValueError(
            f"unknown damping case {case!r}; valid cases are {', '.join(DAMPING_CASES)}"
        )
    check_scheme(scheme)
    omega_f = FORCE_OMEGA if scheme in FORCE_SCHEMES else POSITION_OMEGA
    return Gains.from_damping(
        LEADER_PRESET, (omega_f, DAMPING_CASES[case]), scheme=scheme, K_pp=K_pp
    )
