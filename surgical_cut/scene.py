"""Scene files: YAML -> a validated, typed, immutable scene description (SI units).

A scene says what exists (tissue shape, material, fixed region, tool) and at which
resolution it is simulated. :func:`load_scene` accepts a path or an already-parsed dict and
raises :class:`SceneError` naming the key, the value and what is allowed for anything it
cannot use: unknown keys, wrong types, missing values, out-of-range numbers, a resolution
coarser than the body, a mesh file that is not watertight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

__all__ = [
    "SceneError",
    "Scene",
    "BoxShape",
    "SphereShape",
    "CylinderShape",
    "MeshShape",
    "Material",
    "Plasticity",
    "Resolution",
    "FixedRegion",
    "Tool",
    "load_scene",
    "default_scene_path",
    "DEFAULT_FRACTURE_TOUGHNESS",
    "DEFAULT_TEAR_STRETCH",
    "DEFAULT_BLADE_FRICTION",
    "DEFAULT_BLADE_THICKNESS",
]

#: [J/m^2] the middle of the fracture toughness measured cutting porcine liver with a blade,
#: 163 to 225 J/m^2 (Chanthasopeephan, Desai and Lau, IEEE TBME 2007)
DEFAULT_FRACTURE_TOUGHNESS = 190.0
#: [-] a bond breaks once longer than this many rest lengths: liver tears in tension at
#: strains of a few tenths (human parenchyma, Untaroiu et al., JMBBM 2015; capsule 47 +- 29 %
#: local ultimate strain, Brunon et al., J Biomech 2010), so a stretch of 2 (strain 1) is past
#: all of them: it breaks only what tissue could not hold, never the strains of a press or
#: an incision
DEFAULT_TEAR_STRETCH = 2.0
#: [-] Coulomb friction of a steel blade's sides on wet tissue: an assumption, to be measured
#: for a given tool (lubricated steel on soft tissue is commonly put at 0.1 to 0.4)
DEFAULT_BLADE_FRICTION = 0.2
#: [m] a scalpel blade (a #10 blade is about 0.4 mm thick)
DEFAULT_BLADE_THICKNESS = 0.0004


class SceneError(ValueError):
    """A scene file or dict that cannot be used; the message names key, value and what is
    allowed."""

    def __init__(self, key: str, value: Any, allowed: str):
        self.key, self.value, self.allowed = key, value, allowed
        super().__init__(f"scene key '{key}': got {value!r}; {allowed}")


# ---------------------------------------------------------------------------------------------
# The typed scene


@dataclass(frozen=True)
class BoxShape:
    """Axis-aligned box. ``size`` [m], (3,): extents along x, y, z."""

    size: tuple[float, float, float]

    @property
    def extents(self) -> np.ndarray:
        """Bounding-box extents [m], (3,)."""
        return np.asarray(self.size)


@dataclass(frozen=True)
class SphereShape:
    """Sphere of ``radius`` [m]."""

    radius: float

    @property
    def extents(self) -> np.ndarray:
        return np.full(3, 2.0 * self.radius)


@dataclass(frozen=True)
class CylinderShape:
    """Cylinder of ``radius`` [m] and ``height`` [m] along z."""

    radius: float
    height: float

    @property
    def extents(self) -> np.ndarray:
        return np.array([2.0 * self.radius, 2.0 * self.radius, self.height])


@dataclass(frozen=True, eq=False)
class MeshShape:
    """Watertight, outward-oriented triangle mesh read from ``path``, scaled by ``scale``.

    ``vertices`` [m], (V, 3) float64, relative to the tissue centre; ``triangles`` (T, 3) int32.
    """

    path: Path
    scale: float
    vertices: np.ndarray = field(repr=False)
    triangles: np.ndarray = field(repr=False)

    @property
    def extents(self) -> np.ndarray:
        return self.vertices.max(axis=0) - self.vertices.min(axis=0)


Shape = BoxShape | SphereShape | CylinderShape | MeshShape


@dataclass(frozen=True)
class Plasticity:
    """Müller 2004 plasticity: strain above ``yield_strain`` [-] (Frobenius norm of the elastic
    strain) flows into plastic strain at ``creep`` [1/s], which is capped at ``max_strain`` [-]."""

    yield_strain: float
    creep: float
    max_strain: float


@dataclass(frozen=True)
class Material:
    """Isotropic material: ``youngs_modulus`` [Pa], ``poisson_ratio`` [-], ``density``
    [kg/m^3], ``damping`` [1/s] (mass-proportional); ``plasticity`` None for purely elastic;
    ``fracture_toughness`` [J/m^2], the work a cut takes per area of new cut (the blade's
    force of cutting, ``surgical_cut.haptics.cutting``); ``tear_stretch`` [-] (> 1), the
    ratio of a bond's length to its rest length past which it breaks
    (``surgical_cut.meshless.tearing``)."""

    youngs_modulus: float
    poisson_ratio: float
    density: float
    damping: float
    plasticity: Plasticity | None = None
    fracture_toughness: float = DEFAULT_FRACTURE_TOUGHNESS
    tear_stretch: float = DEFAULT_TEAR_STRETCH

    @property
    def lame(self) -> tuple[float, float]:
        """Lamé parameters (lambda, mu) [Pa]."""
        e, nu = self.youngs_modulus, self.poisson_ratio
        return e * nu / ((1 + nu) * (1 - 2 * nu)), e / (2 * (1 + nu))


@dataclass(frozen=True)
class Resolution:
    """``phyxel_spacing`` [m] between meshless samples; ``grid_cell`` [m] splitting-cubes cell."""

    phyxel_spacing: float
    grid_cell: float


@dataclass(frozen=True)
class FixedRegion:
    """Clamped tissue. ``type`` 'end_faces': slabs of ``depth`` [m] at the ``ends`` ('both',
    'low' or 'high') of ``axis`` (0, 1, 2 for x, y, z); 'none': nothing is fixed."""

    type: str
    axis: int = 0
    depth: float = 0.0
    ends: str = "both"


@dataclass(frozen=True)
class Tool:
    """Blade segment [m] in the tool frame, ``blade_start``/``blade_end`` (3,); shaft radius
    [m]; ``friction`` [-], the Coulomb coefficient between the blade's sides and the tissue;
    ``blade_thickness`` [m], what the sides of a cut close on."""

    blade_start: tuple[float, float, float]
    blade_end: tuple[float, float, float]
    shaft_radius: float
    friction: float = DEFAULT_BLADE_FRICTION
    blade_thickness: float = DEFAULT_BLADE_THICKNESS


@dataclass(frozen=True)
class Scene:
    """One validated scene. Positions are in the tissue frame [m]."""

    shape: Shape
    center: tuple[float, float, float]
    material: Material
    resolution: Resolution
    fixed_region: FixedRegion
    gravity: tuple[float, float, float]
    tool: Tool
    occlusion_samples_per_side: int
    #: "implicit" (backward Euler, a step a frame) or "explicit" (symplectic substeps)
    integrator: str = "implicit"
    source: str = field(default="<dict>", compare=False)  # where it was read from

    @property
    def bounds(self) -> np.ndarray:
        """Axis-aligned bounds of the tissue at rest [m], (2, 3): min row, max row."""
        c = np.asarray(self.center)
        if isinstance(self.shape, MeshShape):
            v = self.shape.vertices
            return np.stack([v.min(axis=0) + c, v.max(axis=0) + c])
        half = 0.5 * self.shape.extents
        return np.stack([c - half, c + half])


# ---------------------------------------------------------------------------------------------
# Validation helpers: each takes the dotted key path so that errors name it.


def _mapping(value: Any, key: str, allowed: Mapping[str, bool]) -> dict:
    """Checks a section: a mapping whose keys are in ``allowed`` (name -> required)."""
    if not isinstance(value, Mapping):
        raise SceneError(key, value, "expected a mapping with keys " + ", ".join(allowed))
    for k in value:
        if k not in allowed:
            raise SceneError(f"{key}.{k}" if key else str(k), value[k],
                             f"unknown key; allowed here: {', '.join(allowed)}")
    for k, required in allowed.items():
        if required and k not in value:
            raise SceneError(f"{key}.{k}" if key else k, None, "required key is missing")
    return dict(value)


def _number(value: Any, key: str, *, low: float | None = None, high: float | None = None,
            low_open: bool = False, high_open: bool = False) -> float:
    """A finite real number (bool refused) within the given bounds."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SceneError(key, value, "expected a finite number")
    lo = "(" if low_open else "["
    hi = ")" if high_open else "]"
    rng = f"{lo}{'-inf' if low is None else low}, {'inf' if high is None else high}{hi}"
    if low is not None and (value < low or (low_open and value == low)):
        raise SceneError(key, value, f"allowed range is {rng}")
    if high is not None and (value > high or (high_open and value == high)):
        raise SceneError(key, value, f"allowed range is {rng}")
    return float(value)


def _positive(value: Any, key: str) -> float:
    return _number(value, key, low=0.0, low_open=True)


def _vec3(value: Any, key: str, *, positive: bool = False) -> tuple[float, float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise SceneError(key, value, "expected a list of 3 numbers")
    check = _positive if positive else _number
    return tuple(check(v, f"{key}[{i}]") for i, v in enumerate(value))  # type: ignore[return-value]


def _choice(value: Any, key: str, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise SceneError(key, value, "allowed values are " + ", ".join(choices))
    return value


_AXES = ("x", "y", "z")


def _shape(data: Any, base_dir: Path) -> Shape:
    key = "tissue.shape"
    kind = _choice(data.get("type") if isinstance(data, Mapping) else data, f"{key}.type",
                   ("box", "sphere", "cylinder", "mesh"))
    if kind == "box":
        d = _mapping(data, key, {"type": True, "size": True})
        return BoxShape(_vec3(d["size"], f"{key}.size", positive=True))
    if kind == "sphere":
        d = _mapping(data, key, {"type": True, "radius": True})
        return SphereShape(_positive(d["radius"], f"{key}.radius"))
    if kind == "cylinder":
        d = _mapping(data, key, {"type": True, "radius": True, "height": True})
        return CylinderShape(_positive(d["radius"], f"{key}.radius"),
                             _positive(d["height"], f"{key}.height"))
    d = _mapping(data, key, {"type": True, "path": True, "scale": False})
    return _mesh_shape(d["path"], _positive(d.get("scale", 1.0), f"{key}.scale"), base_dir)


def _mesh_shape(path_value: Any, scale: float, base_dir: Path) -> MeshShape:
    import trimesh  # only scenes with mesh files pay for the import

    key = "tissue.shape.path"
    if not isinstance(path_value, str) or not path_value:
        raise SceneError(key, path_value, "expected a mesh file path (STL, OBJ, PLY, OFF)")
    path = (base_dir / path_value).resolve()
    if not path.is_file():
        raise SceneError(key, path_value, f"file not found (looked at {path})")
    try:
        mesh = trimesh.load_mesh(path, process=True)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise SceneError(key, path_value, f"not a readable triangle mesh ({exc})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise SceneError(key, path_value, "expected a single triangle mesh")
    if not mesh.is_watertight:
        raise SceneError(key, path_value, "the mesh must be watertight (every edge shared by "
                         "exactly two triangles)")
    if not mesh.is_winding_consistent:
        raise SceneError(key, path_value, "the mesh triangles must be consistently oriented")
    if mesh.volume < 0:  # consistently inward: the same closed surface, turned outward
        mesh.invert()
    vertices = (np.asarray(mesh.vertices, dtype=np.float64) - mesh.bounds.mean(axis=0)) * scale
    return MeshShape(path, scale, vertices, np.asarray(mesh.faces, dtype=np.int32))


def _plasticity(data: Any) -> Plasticity:
    key = "material.plasticity"
    d = _mapping(data, key, {"yield": True, "creep": True, "max": True})
    return Plasticity(_number(d["yield"], f"{key}.yield", low=0.0),
                      _number(d["creep"], f"{key}.creep", low=0.0),
                      _number(d["max"], f"{key}.max", low=0.0))


# ---------------------------------------------------------------------------------------------


def default_scene_path() -> Path:
    """The default scene: the installed share/surgical_cut copy (beside the package in its
    install prefix, as colcon installs it, or in the venv's), else the source checkout's."""
    import sys

    share = Path("share") / "surgical_cut" / "config" / "default_scene.yaml"
    here = Path(__file__).resolve().parent  # <prefix>/lib/pythonX.Y/site-packages/surgical_cut
    prefixes = [here.parents[3]] if len(here.parents) > 3 else []
    for candidate in [p / share for p in prefixes + [Path(sys.prefix)]] + [
            here.parent / "config" / "default_scene.yaml"]:
        if candidate.is_file():
            return candidate
    raise FileNotFoundError("default_scene.yaml is neither installed nor in the source tree")


def load_scene(source: str | Path | Mapping[str, Any]) -> Scene:
    """Reads and validates a scene.

    Args:
        source: path of a YAML scene file, or a dict with the same structure. Relative mesh
            paths are resolved against the file's folder (the working directory for a dict).

    Raises:
        SceneError: the first problem found, naming key, value and what is allowed.
    """
    if isinstance(source, Mapping):
        data, base_dir, name = source, Path.cwd(), "<dict>"
    else:
        import yaml  # only scene files need it (the GPU machine runs dict scenes without it)

        path = Path(source)
        if not path.is_file():
            raise SceneError("scene", str(source), "expected a path to a readable YAML file")
        try:
            data = yaml.safe_load(path.read_text())
        except yaml.YAMLError as exc:
            raise SceneError("scene", str(source), f"not valid YAML ({exc})") from None
        base_dir, name = path.resolve().parent, str(path)

    top = _mapping(data, "", {"tissue": True, "material": True, "resolution": True,
                              "fixed_region": False, "gravity": False, "tool": True,
                              "occlusion": False, "solver": False})

    tissue = _mapping(top["tissue"], "tissue", {"shape": True, "center": False})
    shape = _shape(tissue["shape"], base_dir)
    center = _vec3(tissue.get("center", [0.0, 0.0, 0.0]), "tissue.center")

    mat = _mapping(top["material"], "material", {"youngs_modulus": True, "poisson_ratio": True,
                                                 "density": True, "damping": False,
                                                 "plasticity": False,
                                                 "fracture_toughness": False,
                                                 "tear_stretch": False})
    material = Material(
        youngs_modulus=_positive(mat["youngs_modulus"], "material.youngs_modulus"),
        poisson_ratio=_number(mat["poisson_ratio"], "material.poisson_ratio", low=-1.0,
                              high=0.5, low_open=True, high_open=True),
        density=_positive(mat["density"], "material.density"),
        damping=_number(mat.get("damping", 0.0), "material.damping", low=0.0),
        plasticity=_plasticity(mat["plasticity"]) if "plasticity" in mat else None,
        fracture_toughness=_number(mat.get("fracture_toughness", DEFAULT_FRACTURE_TOUGHNESS),
                                   "material.fracture_toughness", low=0.0),
        tear_stretch=_number(mat.get("tear_stretch", DEFAULT_TEAR_STRETCH),
                             "material.tear_stretch", low=1.0, low_open=True),
    )

    res = _mapping(top["resolution"], "resolution", {"phyxel_spacing": True, "grid_cell": True})
    resolution = Resolution(_positive(res["phyxel_spacing"], "resolution.phyxel_spacing"),
                            _positive(res["grid_cell"], "resolution.grid_cell"))
    smallest = float(shape.extents.min())
    for name_, value in (("phyxel_spacing", resolution.phyxel_spacing),
                         ("grid_cell", resolution.grid_cell)):
        if value > smallest:
            raise SceneError(f"resolution.{name_}", value,
                             f"must not exceed the body's smallest extent, {smallest:g} m")

    fixed = top.get("fixed_region", {"type": "none"})
    ftype = _choice(fixed.get("type") if isinstance(fixed, Mapping) else fixed,
                    "fixed_region.type", ("end_faces", "none"))
    if ftype == "none":
        _mapping(fixed, "fixed_region", {"type": True})
        fixed_region = FixedRegion("none")
    else:
        f = _mapping(fixed, "fixed_region", {"type": True, "axis": True, "depth": True,
                                             "ends": False})
        axis = _AXES.index(_choice(f["axis"], "fixed_region.axis", _AXES))
        half_length = 0.5 * float(shape.extents[axis])
        depth = _number(f["depth"], "fixed_region.depth", low=0.0, high=half_length,
                        low_open=True, high_open=True)
        ends = _choice(f.get("ends", "both"), "fixed_region.ends", ("both", "low", "high"))
        fixed_region = FixedRegion("end_faces", axis, depth, ends)

    gravity = _vec3(top.get("gravity", [0.0, 0.0, -9.81]), "gravity")

    t = _mapping(top["tool"], "tool", {"blade": True, "shaft_radius": True, "friction": False,
                                       "blade_thickness": False})
    blade = _mapping(t["blade"], "tool.blade", {"start": True, "end": True})
    blade_start = _vec3(blade["start"], "tool.blade.start")
    blade_end = _vec3(blade["end"], "tool.blade.end")
    if np.allclose(blade_start, blade_end):
        raise SceneError("tool.blade.end", list(blade_end), "the blade must have a length > 0")
    tool = Tool(blade_start, blade_end, _positive(t["shaft_radius"], "tool.shaft_radius"),
                _number(t.get("friction", DEFAULT_BLADE_FRICTION), "tool.friction", low=0.0),
                _positive(t.get("blade_thickness", DEFAULT_BLADE_THICKNESS),
                          "tool.blade_thickness"))

    occ = _mapping(top.get("occlusion", {}), "occlusion", {"samples_per_side": False})
    samples = occ.get("samples_per_side", 16)
    if isinstance(samples, bool) or not isinstance(samples, int) or not 1 <= samples <= 32:
        raise SceneError("occlusion.samples_per_side", samples,
                         "expected an integer in [1, 32] (a mask row is one 32-bit word)")

    solver = _mapping(top.get("solver", {}), "solver", {"integrator": False})
    integrator = _choice(solver.get("integrator", "implicit"), "solver.integrator",
                         ("explicit", "implicit"))

    return Scene(shape, center, material, resolution, fixed_region, gravity, tool, samples,
                 integrator, name)
