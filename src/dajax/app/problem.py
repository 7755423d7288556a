"""What a command works on: a cell read once into its system (one per scheme), scenario,
cost weights and run options, each built once, on first use, and then handed to the library.

    problem = Problem.from_file("cell.toml")  # or Problem.from_file(): the paper's cell
    rollout(problem.system("force_position"), gains, problem.scenario, "force_position")
"""

from __future__ import annotations

import functools

import jax

from ..model.gains import paper_gains
from ..tuning.objectives import objective
from ..tuning.robust import evaluate_on_plants, robust_objective, sample_systems
from .cell import Cell, read_cell


class Problem:
    """A cell (``Cell``) and the objects it describes.

    Each object is built on its first use and kept: ``scenario``, ``weights``,
    ``system`` of each scheme, ``key``, and for robust tuning the sampled plants of
    each scheme. A cell that cannot build one raises the ``ValueError`` naming its key when
    that object is first asked for.

    Args:
        cell: the settings (a cell file's, with the command line's over them, or the ones a
            run folder recorded: ``dajax.app.recorded.recorded_cell``).
    """

    def __init__(self, cell: Cell):
        self.cell = cell
        self._systems: dict = {}
        self._plants: dict = {}

    @classmethod
    def from_file(cls, path=None) -> Problem:
        """The problem of a cell file.

        Args:
            path: the TOML file, or None for the paper's cell.

        Returns:
            Its problem.

        Raises:
            ValueError: the file cannot be read, or a key of it is unknown or bad
                (``read_cell``).
        """
        return cls(read_cell(path) if path is not None else Cell({}, {}))

    def get(self, name: str, default=None):
        """A setting of the cell (``Cell.get``)."""
        return self.cell.get(name, default)

    @functools.cached_property
    def scenario(self):
        """The cell's [`Scenario`][dajax.Scenario]."""
        return self.cell.scenario()

    @functools.cached_property
    def weights(self):
        """The cell's [`CostWeights`][dajax.CostWeights]."""
        return self.cell.weights()

    def system(self, scheme: str):
        """The cell's [`DualArm`][dajax.DualArm] for ``scheme``."""
        if scheme not in self._systems:
            self._systems[scheme] = self.cell.system(scheme)
        return self._systems[scheme]

    @property
    def schemes(self) -> list[str]:
        """The schemes the cell runs (``run.schemes``)."""
        return self.cell.get("run.schemes")

    @property
    def presets(self) -> list[str]:
        """The preset gain sets the cell runs, or starts from (``run.presets``)."""
        return self.cell.get("run.presets")

    @functools.cached_property
    def key(self) -> jax.Array:
        """The PRNG key of the noise (``run.seed``)."""
        return jax.random.key(self.cell.get("run.seed"))

    @property
    def grad_checkpoint(self) -> int | None:
        """Steps per rematerialised chunk of the gradient (``run.grad_checkpoint``), or None."""
        return self.cell.get("run.grad_checkpoint") or None

    @property
    def robust(self) -> dict | None:
        """The robust-tuning settings of the cell (its ``[robust]`` table and defaults), or
        None where it has no ``[robust]`` table."""
        if not self.cell.robust:
            return None
        return {
            "plants": self.cell.get("robust.plants"),
            "spread": self.cell.spread(),
            "risk": self.cell.get("robust.risk"),
            "alpha": self.cell.get("robust.alpha"),
            "seed": self.cell.get("run.seed"),
        }

    def one_scheme(self, command: str, flag: str = "--scheme") -> str:
        """The one scheme ``simulate``, ``sweep`` or ``certify`` (of a gains file without one)
        runs: the cell's, if it names one; ``flag`` is the option that chooses it."""
        schemes = self.schemes
        if len(schemes) != 1:
            raise ValueError(
                f"{self.cell.where('run.schemes')}: run.schemes lists {len(schemes)} schemes "
                f"({', '.join(schemes)}); dajax {command} runs one: choose it with {flag}"
            )
        return schemes[0]

    def preset(self, case: str, scheme: str):
        """The paper's ``case`` preset for ``scheme``, on the cell's contact stiffness."""
        return paper_gains(case, scheme, self.system(scheme).K_pp)

    def plants(self, scheme: str) -> tuple:
        """(plants, options) of robust tuning for ``scheme``: the plants sampled around the
        cell's system, and the ``model``, ``weights`` and ``keys`` the controllers run them
        with (they believe the cell itself)."""
        if scheme not in self._plants:
            settings, key, system = self.robust, self.key, self.system(scheme)
            n = settings["plants"]
            plants = sample_systems(system, jax.random.fold_in(key, 1), n, settings["spread"])
            options = dict(model=system, weights=self.weights)
            options["keys"] = jax.random.split(jax.random.fold_in(key, 2), n)
            self._plants[scheme] = plants, options
        return self._plants[scheme]

    def objective(self, scheme: str):
        """The tuning objective of ``scheme``: the cost on the cell, or for a robust cell the
        risk over its plants."""
        settings = self.robust
        if settings:
            plants, options = self.plants(scheme)
            return robust_objective(
                plants,
                self.scenario,
                scheme,
                **options,
                risk=settings["risk"],
                alpha=settings["alpha"],
                grad_checkpoint=self.grad_checkpoint,
            )
        return objective(
            self.system(scheme),
            self.scenario,
            scheme,
            weights=self.weights,
            key=self.key,
            grad_checkpoint=self.grad_checkpoint,
        )

    def on_plants(self, scheme: str, gains) -> dict:
        """The cost and divergence of ``gains`` on each of the robust cell's plants."""
        plants, options = self.plants(scheme)
        return evaluate_on_plants(plants, gains, self.scenario, scheme, **options)._asdict()
