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
#: chosen for, and a fingerprint of the system and scenario (``dajax.core.storage.gains_record``).
GAINS_RECORD = ("scheme", "fingerprint")


@pytree_dataclass
class Gains:
    """Diagonals of the four gain matrices of the two controllers.

    In the position schemes ``K_pf`` and ``K_df`` are the paper's ``K_fp`` and ``K_fd``
    (eq. 20); in the force schemes they are the force PD's (eq. 18).

    Attributes:
        K_pb: the leader's proportional gains (eq. 10), shape (3,), 1/s^2, each > 0.
        K_db: the leader's derivative gains (eq. 10), shape (3,), 1/s, each > 0.
        K_pf: the follower's proportional gains, shape (3,), each > 0: 1/s^2 in the force
            schemes, m/(N s^2) in the position schemes.
        K_df: the follower's derivative gains, shape (3,), each > 0: 1/s in the force
            schemes, m/(N s) in the position schemes.

    Raises:
        ValueError: if a field is not of shape (3,), not finite, or not > 0.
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
        """Gains from a natural frequency and a damping ratio for each loop.

        Each loop ``s^2 + k_d s + k_p`` gets ``k_p = omega^2`` and ``k_d = 2 zeta omega``. In
        the position schemes the follower's loop is ``K_fp K_pp`` and ``K_fd K_pp``, so its
        gains are divided by ``K_pp``.

        Args:
            leader: the leader's ``(omega, zeta)``, each a scalar or shape (3,); omega in
                rad/s, zeta dimensionless, each > 0.
            follower: the follower's ``(omega, zeta)``, as ``leader``.
            scheme: a name of ``dajax.SCHEMES``; required, since the same pair gives gains
                a factor ``K_pp`` apart in the force and the position schemes.
            K_pp: the contact stiffness the position schemes divide by, shape (3,),
                (N/m, N/m, N m/rad); default: that of ``paper_system(scheme)``.

        Returns:
            The Gains, each field of shape (3,).

        Raises:
            ValueError: without ``scheme``, for an unknown one, or naming the loop
                ("leader", "follower") whose pair is not two positive values of shape ()
                or (3,).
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
        """B gain sets in one Gains whose leaves have shape (B, 3), for sweeps.

        Args:
            K_pb: the leader's proportional gains, shape (B, 3), 1/s^2.
            K_db: the leader's derivative gains, shape (B, 3), 1/s.
            K_pf: the follower's proportional gains, shape (B, 3).
            K_df: the follower's derivative gains, shape (B, 3).

        Returns:
            One Gains whose fields have shape (B, 3).

        Raises:
            ValueError: if a field is not of shape (B, 3) with B >= 1, if the fields' B
                differ, or naming the first gain set with an entry not finite and > 0.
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
        """The four fields as plain lists, for JSON.

        Returns:
            ``{"K_pb": [...], "K_db": [...], "K_pf": [...], "K_df": [...]}``, three floats each.
        """
        return {k: [float(v) for v in getattr(self, k)] for k in ("K_pb", "K_db", "K_pf", "K_df")}

    @classmethod
    def from_dict(cls, data: dict) -> Gains:
        """The inverse of ``to_dict``.

        The record a run folder's gains file adds (``GAINS_RECORD``) is ignored.

        Args:
            data: a dict with exactly the keys ``K_pb``, ``K_db``, ``K_pf``, ``K_df`` (each
                three numbers), and optionally those of ``GAINS_RECORD``.

        Returns:
            The Gains.

        Raises:
            ValueError: on missing or extra keys, or gains out of range.
        """
        keys = {"K_pb", "K_db", "K_pf", "K_df"}
        if not isinstance(data, dict) or set(data) - set(GAINS_RECORD) != keys:
            got = sorted(data, key=str) if isinstance(data, dict) else type(data).__name__
            raise ValueError(f"gains need exactly the keys {sorted(keys)}, got {got}")
        return cls(**{k: data[k] for k in sorted(keys)})


def check_gain_set(gains, name: str = "gains", hint: str = "") -> Gains:
    """Check that ``gains`` is one gain set (every leaf of shape (3,)).

    Args:
        gains: the value to check.
        name: what it is called in the error message.
        hint: what to do with a batch instead, added to the message.

    Returns:
        ``gains`` itself.

    Raises:
        ValueError: naming ``name``, if ``gains`` is not a Gains or is a batch.
    """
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
    """The four gain diagonals from the natural frequency and damping ratio of each loop.

    ``k_p = omega^2`` and ``k_d = 2 zeta omega``, broadcast to a trailing axis of 3; the
    follower's gains are divided by ``K_pp`` in the position schemes. The values are not
    checked (traceable, for sweeps).

    Args:
        leader_omega: the leader's natural frequency, rad/s, shape (), (3,) or (B, 1).
        leader_zeta: the leader's damping ratio, dimensionless, shaped as ``leader_omega``.
        follower_omega: the follower's natural frequency, rad/s, shaped as ``leader_omega``.
        follower_zeta: the follower's damping ratio, shaped as ``leader_omega``.
        scheme: a name of ``dajax.SCHEMES``.
        K_pp: the contact stiffness of the position schemes, shape (3,), (N/m, N/m,
            N m/rad); default: that of ``paper_system(scheme)``.

    Returns:
        A dict of the fields of [`Gains`][dajax.Gains] (``K_pb``, ``K_db``, ``K_pf``, ``K_df``),
        each of shape (3,) for inputs of shape () or (3,), (B, 3) for (B, 1).

    Raises:
        ValueError: for an unknown ``scheme``, or a ``K_pp`` not of shape (3,) and > 0.
    """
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
    """The natural frequency and damping ratio of each loop, per axis, that ``gains`` imply.

    The inverse of [`damping_fields`][dajax.damping_fields]: ``omega = sqrt(k_p)``,
    ``zeta = k_d / (2 omega)``, the follower's gains multiplied by ``K_pp`` in the position
    schemes.

    Args:
        gains: one gain set (fields of shape (3,)) or a batch (shape (B, 3)).
        scheme: a name of ``dajax.SCHEMES``.
        K_pp: the contact stiffness of the position schemes, shape (3,), (N/m, N/m,
            N m/rad); default: that of ``paper_system(scheme)``.

    Returns:
        A dict with keys ``leader_omega``, ``follower_omega`` (rad/s) and ``leader_zeta``,
        ``follower_zeta`` (dimensionless): NumPy arrays shaped like the gains' fields.

    Raises:
        ValueError: for an unknown ``scheme``.
    """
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
    """The assumed gain preset of a damping case.

    The leader's loop is [`LEADER_PRESET`][dajax.LEADER_PRESET]; the follower's has the damping
    ratio of ``case`` ([`DAMPING_CASES`][dajax.DAMPING_CASES]) and the natural frequency
    ``FORCE_OMEGA`` or ``POSITION_OMEGA``.

    Args:
        case: ``"overdamped"``, ``"critical"`` or ``"underdamped"``.
        scheme: a name of ``dajax.SCHEMES``.
        K_pp: the contact stiffness that sets the follower's gains in the position schemes,
            shape (3,), (N/m, N/m, N m/rad); default: that of ``paper_system(scheme)``.

    Returns:
        The Gains, each field of shape (3,).

    Raises:
        ValueError: for an unknown ``case`` or ``scheme``.
    """
    if case not in DAMPING_CASES:
        raise ValueError(
            f"unknown damping case {case!r}; valid cases are {', '.join(DAMPING_CASES)}"
        )
    check_scheme(scheme)
    omega_f = FORCE_OMEGA if scheme in FORCE_SCHEMES else POSITION_OMEGA
    return Gains.from_damping(
        LEADER_PRESET, (omega_f, DAMPING_CASES[case]), scheme=scheme, K_pp=K_pp
    )
