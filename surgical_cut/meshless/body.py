"""The elastic body of a scene: the phyxels and everything that writes them."""

from __future__ import annotations

import numpy as np
import warp as wp

from ..occlusion import OcclusionDisks, OcclusionStats
from ..scene import Scene
from .control import Control
from .explicit.solver import Solver
from .implicit.solver import ImplicitSolver
from .model import Model, State
from .pieces import Pieces, PieceStats
from .rest_map import RestMap
from .sampling import sample_phyxels
from .substepper import Substepper, SubstepStats
from .tearing import Tearing

__all__ = ["ElasticBody"]


class ElasticBody:
    """The meshless elastic body of ``scene`` on ``device``, and the only writer of its model.

    It owns the ``model`` (rest positions, neighbour rows, moment inverses, volumes, pair
    weights, fixed phyxels), the current ``state`` (x, v, plastic strain) with the
    ``substepper`` that advances it, the ``solver`` (the scene's integrator), the
    ``occlusion`` disks that weaken bonds across cuts, the ``tearing`` that breaks bonds
    stretched past the material's tearing stretch, the ``pieces`` cut or torn loose and the
    map from the deformed body back to rest space. Others read these; only the body's methods
    change them.

    Args:
        scene: a validated scene.
        device: a Warp device alias (``"cpu"``, ``"cuda:0"``).
    """

    def __init__(self, scene: Scene, device: str):
        self.model = Model(sample_phyxels(scene, device=device), scene.material,
                           scene.resolution.phyxel_spacing, device)
        integrator = ImplicitSolver if scene.integrator == "implicit" else Solver
        self.solver = integrator(self.model, scene.gravity, scene.material.damping)
        self.substepper = Substepper(self.solver)
        self.occlusion = OcclusionDisks(self.model, scene.occlusion_samples_per_side)
        self.tearing = Tearing(self.model, scene.material.tear_stretch)
        self._rest_map = RestMap(self.model)
        g = np.asarray(scene.gravity, np.float64)
        #: gravity's direction (unit), None without gravity
        self.down = g / np.linalg.norm(g) if np.linalg.norm(g) > 0 else None
        if self.down is not None:
            # a piece lying wholly beyond the body's own extent past its lowest rest point
            corners = np.array(np.meshgrid(*scene.bounds.T)).reshape(3, -1).T @ self.down
            self._park_floor = 2 * corners.max() - corners.min()

    @property
    def state(self) -> State:
        """The current state (positions, velocities, plastic strain)."""
        return self.substepper.state

    @property
    def pieces(self) -> Pieces:
        """The pieces of the bond graph (labels, rigid pieces, parked ones)."""
        return self.solver.pieces

    @property
    def spacing(self) -> float:
        """The phyxel spacing [m]."""
        return self.model.spacing

    # -- the blade ---------------------------------------------------------------------------

    def to_rest(self, points: np.ndarray) -> np.ndarray:
        """Rest positions [m] (P, 3) of deformed points [m] (P, 3) (``RestMap``; the phyxels
        of rigid pieces do not count)."""
        return self._rest_map(self.state, points, self.pieces.piece)

    def release_pierced(self, control: Control, shape: wp.Mesh) -> None:
        """Drops ``control``'s contact radius, on the device, when its blade tip stands in
        the tissue (its rest-space image inside the initial surface ``shape``)."""
        self._rest_map.release_pierced(self.state, self.pieces.piece, control, shape)

    # -- a cut -------------------------------------------------------------------------------

    def occlude(self, triangles: np.ndarray, mesh: wp.Mesh) -> OcclusionStats:
        """The occlusion disks of the pairs that rest-space cut triangles (K, 3, 3) [m] pass
        between (``mesh`` their BVH) weaken those pairs' bonds."""
        return self.occlusion.update(triangles, mesh)

    def refit(self, occluded: OcclusionStats) -> PieceStats:
        """After ``occlude`` weakened bonds (``occluded``, what it returned): the moment
        matrices of the phyxels whose bonds changed are refitted, the solver refreshed, and
        the pieces relabelled when a bond reached 0 (a bond weakened splits nothing)."""
        self.model.update_mls(self.occlusion.changed)
        self.solver.refresh()
        return self.pieces.update() if occluded.newly_severed else self.pieces.stats

    def tear(self) -> tuple[np.ndarray, PieceStats] | None:
        """After a step: the bonds stretched past the tearing stretch break (``Tearing``),
        the rows of their phyxels are refitted, the solver refreshed and the pieces
        relabelled, as after a cut that severs them. Returns the torn bonds' rest positions
        [m] (P, 2, 3), one row a bond, with the pieces' stats; None when none broke."""
        pairs = self.tearing.tear(self.state)
        if not len(pairs):
            return None
        self.model.update_mls(self.tearing.changed)
        self.solver.refresh()
        return self.model.rest.numpy()[pairs].astype(np.float64), self.pieces.update()

    # -- the motion --------------------------------------------------------------------------

    def step(self, control: Control, dt: float, meanwhile=None) -> SubstepStats:
        """One frame of ``dt`` [s] under the tool's ``control`` (``Substepper.frame``;
        ``meanwhile`` runs on the host while the device steps)."""
        return self.substepper.frame(control, dt, meanwhile)

    def contact_response(self) -> tuple[np.ndarray, float] | None:
        """The direction the tissue pushes the tool after the last frame (unit, 0: none)
        and its stiffness [N/m] along it; None when the integrator cannot probe
        (``SolverBase.contact_response``)."""
        return self.solver.contact_response()

    def park_fallen(self) -> PieceStats | None:
        """Fixes where they lie the free pieces that fell farther below the body than it is
        tall (nothing is below the tissue); the pieces' stats when one was parked."""
        if self.down is not None and self.pieces.park(self.state, self.down, self._park_floor):
            return self.pieces.stats
        return None

    def reset(self) -> None:
        """Back to the uncut body at rest."""
        self.substepper.reset()
        self.occlusion.reset()
        self.tearing.reset()
        self.pieces.reset()  # first: it unfixes the parked phyxels, which the fits read
        self.model.pair_weights.fill_(1.0)
        self.model.update_mls()
        self.solver.refresh()
