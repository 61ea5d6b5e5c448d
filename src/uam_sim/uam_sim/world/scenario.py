"""Scenario files: strict YAML loading into frozen dataclasses (DESIGN §11, §12).

A scenario is a YAML mapping whose allowed keys, types and ranges are listed in
``SCHEMA`` below (the single source of truth; ``describe_schema()`` prints it). An unknown
key, a missing required field, a wrong type or an out-of-range value raises
:class:`ScenarioError` whose message starts with the dotted key (``plant.surface.friction_mu``)
and states the allowed range or choices.

Frames: W is ENU, rotations are given as ``rot_zyx_deg: [a, b, c]`` meaning
``Rz(a) Ry(b) Rx(c)`` in degrees (DESIGN §2). The camera is rigidly mounted with
``R_c = Rz(yaw0)^T R_v``, so a level body at the nominal yaw ``yaw0`` sees along the
virtual camera. The tag must lie on the surface plane, its normal along the surface normal.

The ``controller`` block is kept as a plain read-only mapping of finite floats (or lists of
finite floats) under identifier-like names; the control core's dataclasses check which
names exist and what they mean.

Trajectories (image-moment references ``q*`` in the virtual frame V, metres, ``q*_z`` =
``mission.contact_depth_m``; ``t`` from the start of sliding):

- ``ramp_sine``: ``q* = [x0 + x_rate t, y_amp sin(y_omega t), depth]`` (Table I);
- ``rectangle``: the rectangle of ``width_m`` x ``height_m`` centred at ``center_m``,
  run at ``speed_mps`` from its (-x, -y) corner towards +x, ``laps`` times (Task A);
- ``hold``: ``q* = [x0, y0, depth]`` (Task B).
"""

from dataclasses import dataclass, field, fields, replace
import math
import os
from types import MappingProxyType
from typing import Any, Dict, Mapping, Optional, Tuple

import numpy as np
from numpy.typing import NDArray
from uam_common.errors import ConfigError
from uam_common.geometry import rot_z, rot_zyx
from uam_common.settings import default_of, spec_of
from uam_common.share import data_dirs
from uam_control.trajectory import TRAJECTORY_FIELDS, TrajectorySettings
import yaml

from .camera import CameraConfig, CameraConfigError, ImagingConfig, TagCamera
from .disturbances import Disturbance, DisturbanceError, DisturbanceSettings, GustConfig
from .plant import Plant, PlantConfig, PlantConfigError, SurfaceConfig
from .realism import RealismConfig, RealismError, true_plant_config


Vec3 = NDArray[np.float64]


class ScenarioError(ValueError):
    """A scenario file is invalid; the message names the dotted key and the allowed range."""


@dataclass(frozen=True)
class Field:
    """One leaf of the schema: a type, bounds or choices, and whether it is required."""

    kind: str  # 'float', 'int', 'str', 'bool', 'vec3', 'vec2', 'choice', 'mapping'
    lo: float = -math.inf
    hi: float = math.inf
    choices: Tuple[str, ...] = ()
    required: bool = True
    default: Any = None
    doc: str = ''

    def allowed(self) -> str:
        """Return the allowed values as text for error messages."""
        if self.kind == 'choice':
            return f'one of {list(self.choices)}'
        if self.kind in ('float', 'int'):
            return f'{self.kind} in [{self.lo}, {self.hi}]'
        if self.kind in ('vec3', 'vec2'):
            return f'{self.kind[-1]} numbers each in [{self.lo}, {self.hi}]'
        return self.kind


def _f(lo: float, hi: float, doc: str = '', required: bool = True, default: Any = None) -> Field:
    return Field('float', lo, hi, required=required, default=default, doc=doc)


def _v3(bound: float, doc: str = '', required: bool = True, default: Any = None) -> Field:
    return Field('vec3', -bound, bound, required=required, default=default, doc=doc)


_REQUIRED: Any = object()     # _setting_field: the scenario must give the key


def _setting_field(cls: Any, name: str, default: Any = _REQUIRED, **override: Any) -> Field:
    """Return the schema field of the setting ``cls.<name>``: its range, choices and doc.

    Required unless ``default`` is given (None: an optional value). ``override`` replaces
    parts of the setting's metadata where the scenario is stricter than the core (the
    DESIGN §11 floors of the realism the paper's tables assume).
    """
    s = replace(spec_of(cls, name), **override)
    required = default is _REQUIRED
    default = None if required else default
    if s.choices:
        return Field('choice', choices=s.choices, required=required, default=default,
                     doc=s.description())
    lo, hi = s.bounds or (-math.inf, math.inf)
    kind = f'vec{s.size}' if s.kind == 'vec' else s.kind
    return Field(kind, lo, hi, required=required, default=default, doc=s.description())


def _defaulted(cls: Any, name: str, **override: Any) -> Field:
    """Return the optional schema field of ``cls.<name>`` with the setting's default."""
    return _setting_field(cls, name, default_of(cls, name), **override)


def _fields_of(cls: Any, names: Tuple[str, ...], required: Tuple[str, ...] = ()
               ) -> Dict[str, Field]:
    """Return the schema fields of ``names`` of ``cls`` (``required`` ones without default)."""
    return {n: _setting_field(cls, n) if n in required else _defaulted(cls, n) for n in names}


SURFACE_SCHEMA = {
    **_fields_of(SurfaceConfig, ('point_w', 'normal_w', 'stiffness_n_per_m',
                                 'damping_ns_per_m'), required=('point_w', 'normal_w',
                                                                'stiffness_n_per_m',
                                                                'damping_ns_per_m')),
    'friction_mu': _setting_field(SurfaceConfig, 'friction_mu', lo=0.1,
                                  doc='Coulomb friction coefficient (DESIGN §11: >= 0.1)'),
    'friction_v_eps_mps': _defaulted(SurfaceConfig, 'friction_v_eps_mps'),
}

PLANT_SCHEMA = {
    **_fields_of(PlantConfig, ('mass_kg', 'attitude_tau_s', 'max_thrust_n', 'max_tilt_rad',
                               'tool_offset_b', 'camera_offset_b'),
                 required=('mass_kg', 'attitude_tau_s', 'max_thrust_n', 'max_tilt_rad',
                           'tool_offset_b')),
    'sensor_rot_zyx_deg': _v3(360.0, 'force sensor frame in B, deg', False, (0.0, 0.0, 0.0)),
    'sensor_noise_n': _setting_field(PlantConfig, 'sensor_noise_n', lo=0.1,
                                     doc='force-sensor noise std per axis (DESIGN §11: >= 0.1)'),
    **_fields_of(PlantConfig, ('sensor_bias_n', 'tool_stiffness_n_per_m',
                               'tool_damping_ns_per_m'), required=('sensor_bias_n',)),
    'surface': SURFACE_SCHEMA,
}

CAMERA_SCHEMA = {
    **_fields_of(CameraConfig, ('width', 'height', 'focal_px', 'blur_sigma_px', 'noise_sigma',
                                'tag_family', 'tag_id', 'tag_size_m'),
                 required=('focal_px', 'blur_sigma_px', 'noise_sigma', 'tag_size_m')),
    'corner_jitter_px': _setting_field(CameraConfig, 'corner_jitter_px', lo=0.3,
                                       doc='per-frame corner jitter (DESIGN §11: >= 0.3)'),
}


# The realism terms are uam_sim.world.realism.RealismConfig's (names, ranges, defaults).
REALISM_SCHEMA = {f.name: _defaulted(RealismConfig, f.name) for f in fields(RealismConfig)}
# camera.imaging: uam_sim.world.camera.ImagingConfig's terms (its frame rate is rates.camera_hz).
CAMERA_SCHEMA['imaging'] = ('optional', {
    f.name: _defaulted(ImagingConfig, f.name)
    for f in fields(ImagingConfig) if f.name != 'frame_rate_hz'})

# disturbance.gust: uam_sim.world.disturbances.GustConfig's settings.
GUST_SCHEMA = {f.name: _setting_field(GustConfig, f.name) if f.name in ('direction_w', 'mean_n')
               else _defaulted(GustConfig, f.name) for f in fields(GustConfig)}

# The trajectory vocabulary is the controller's (uam_control.trajectory.TrajectorySettings:
# names, ranges, types); a scenario takes these types, and these fields with a default.
TRAJECTORY_TYPES = ('ramp_sine', 'rectangle', 'hold')
_TRAJECTORY_DEFAULTS = {'rectangle': {'laps': 1}, 'hold': {'x0_m': 0.0, 'y0_m': 0.0}}


TRAJECTORY_SCHEMAS = {
    ttype: {'type': Field('choice', choices=TRAJECTORY_TYPES),
            **{name: _setting_field(TrajectorySettings, name,
                                    _TRAJECTORY_DEFAULTS.get(ttype, {}).get(name, _REQUIRED))
               for name in TRAJECTORY_FIELDS[ttype]}}
    for ttype in TRAJECTORY_TYPES}

MISSION_SCHEMA = {
    'standoff_m': _f(0.0, 5.0, 'extra depth before contact, m'),
    'contact_depth_m': _f(0.01, 10.0, 'q*_z while in contact, m'),
    'retreat_m': _f(0.0, 5.0, 'extra depth when retreating, m'),
    'touch_speed_mps': _f(1e-4, 1.0, 'approach speed within slow_zone_m of the contact '
                          'depth, m/s (keeps the contact onset under 1.5 h*)', False, 0.03),
    'slow_zone_m': _f(1e-3, 1.0, 'the slow part of the approach, m', False, 0.05),
    'f_abort_n': _f(0.0, 1e3, 'contact force above this -> RETREAT, N (0 = 2 h*_z)', False,
                    0.0),
    'trajectory': 'trajectory',  # validated with TRAJECTORY_SCHEMAS[type]
}

SCHEMA: Dict[str, Any] = {
    'name': Field('str'),
    'description': Field('str', required=False, default=''),
    'duration_s': _f(0.1, 3600.0, 'simulated time, s'),
    'seed': Field('int', 0, 2 ** 31 - 1, required=False, default=0),
    'rates': {
        'physics_hz': _setting_field(PlantConfig, 'physics_rate_hz'),
        'camera_hz': _defaulted(ImagingConfig, 'frame_rate_hz'),
        'control_hz': _f(1.0, 1000.0, 'controller rate, Hz', False, 50.0),
    },
    'camera_delay_frames': Field('int', 0, 50, required=False, default=1),
    'disturbance': {
        'kind': _setting_field(DisturbanceSettings, 'kind'),
        'std_n': _defaulted(DisturbanceSettings, 'std_n'),
        'tau_s': _defaulted(DisturbanceSettings, 'tau_s'),
        'gust': ('optional', GUST_SCHEMA),
    },
    'plant': PLANT_SCHEMA,
    'realism': ('optional', REALISM_SCHEMA),
    'camera': CAMERA_SCHEMA,
    'tag': {
        'center_w': _v3(1e3, 'tag centre in W, m'),
        'rot_zyx_deg': _v3(360.0, 'tag frame in W (x right, y up, z out of the face), deg'),
    },
    'virtual_camera': {'rot_zyx_deg': _v3(360.0, 'R_v, deg')},
    'start': {
        'p0_w': _v3(1e3, 'initial body position in W, m'),
        'yaw0_deg': _f(-360.0, 360.0, 'nominal yaw, deg'),
    },
    'controller': Field('mapping'),
    'mission': MISSION_SCHEMA,
}


def _type_name(v: Any) -> str:
    return type(v).__name__


def _leaf(path: str, spec: Field, value: Any) -> Any:
    k = spec.kind
    if k == 'float' or k == 'int':
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f'{path}: {value!r} ({_type_name(value)}) is not a number; '
                                f'allowed: {spec.allowed()}')
        if k == 'int' and not isinstance(value, int):
            raise ScenarioError(f'{path}: {value!r} must be an integer; allowed: {spec.allowed()}')
        v = float(value)
        if not math.isfinite(v) or not spec.lo <= v <= spec.hi:
            raise ScenarioError(f'{path}: {value!r} is out of range; allowed: {spec.allowed()}')
        return int(value) if k == 'int' else v
    if k in ('vec3', 'vec2'):
        n = int(k[-1])
        if not isinstance(value, (list, tuple)) or len(value) != n:
            raise ScenarioError(f'{path}: {value!r} must be a list of {n} numbers; '
                                f'allowed: {spec.allowed()}')
        return tuple(_leaf(f'{path}[{i}]', _f(spec.lo, spec.hi), x) for i, x in enumerate(value))
    if k == 'str':
        if not isinstance(value, str) or not value.strip():
            raise ScenarioError(f'{path}: {value!r} must be a non-empty string')
        return value
    if k == 'choice':
        if value not in spec.choices:
            raise ScenarioError(f'{path}: {value!r} is not allowed; allowed: {spec.allowed()}')
        return value
    if k == 'mapping':
        return _gains(path, value)
    raise ScenarioError(f'{path}: internal schema error (kind {k!r})')  # pragma: no cover


def _gains(path: str, value: Any) -> Mapping[str, Any]:
    if not isinstance(value, dict) or not value:
        raise ScenarioError(f'{path}: must be a non-empty mapping of name -> number')
    out = {}
    for key, v in value.items():
        sub = f'{path}.{key}'
        if not isinstance(key, str) or not key.isidentifier():
            raise ScenarioError(f'{sub}: gain names must be identifiers (letters, digits, _)')
        if isinstance(v, (list, tuple)):
            out[key] = tuple(_leaf(f'{sub}[{i}]', _f(-1e9, 1e9), x) for i, x in enumerate(v))
        else:
            out[key] = _leaf(sub, _f(-1e9, 1e9), v)
    return MappingProxyType(out)


def _section(path: str, schema: Dict[str, Any], data: Any) -> Dict[str, Any]:
    if not isinstance(data, dict):
        raise ScenarioError(f'{path or "<top>"}: must be a mapping with keys {sorted(schema)}')
    unknown = sorted(str(k) for k in data if k not in schema)
    if unknown:
        where = f'{path}.{unknown[0]}' if path else unknown[0]
        raise ScenarioError(f'{where}: unknown key; allowed keys here: {sorted(schema)}')
    out: Dict[str, Any] = {}
    for key, spec in schema.items():
        sub = f'{path}.{key}' if path else key
        if isinstance(spec, tuple) and spec[0] == 'optional':
            out[key] = None if data.get(key) is None else _section(sub, spec[1], data[key])
            continue
        if key not in data:
            if isinstance(spec, Field) and not spec.required:
                out[key] = spec.default
                continue
            allowed = spec.allowed() if isinstance(spec, Field) else 'a mapping'
            raise ScenarioError(f'{sub}: required field missing; allowed: {allowed}')
        if isinstance(spec, dict):
            out[key] = _section(sub, spec, data[key])
        elif spec == 'trajectory':
            t = data[key]
            if not isinstance(t, dict) or t.get('type') not in TRAJECTORY_SCHEMAS:
                got = t.get('type') if isinstance(t, dict) else t
                raise ScenarioError(f'{sub}.type: {got!r} is not allowed; allowed: one of '
                                    f'{list(TRAJECTORY_TYPES)}')
            out[key] = _section(sub, TRAJECTORY_SCHEMAS[t['type']], t)
        else:
            out[key] = _leaf(sub, spec, data[key])
    return out


def describe_schema(schema: Optional[Dict[str, Any]] = None, indent: int = 0) -> str:
    """Return the schema as indented text: key, allowed values, required/default, meaning."""
    schema = SCHEMA if schema is None else schema
    lines = []
    pad = '  ' * indent
    for key, spec in schema.items():
        if isinstance(spec, dict):
            lines.append(f'{pad}{key}:')
            lines.append(describe_schema(spec, indent + 1))
        elif isinstance(spec, tuple):
            lines.append(f'{pad}{key}: (optional mapping)')
            lines.append(describe_schema(spec[1], indent + 1))
        elif spec == 'trajectory':
            for tname, tschema in TRAJECTORY_SCHEMAS.items():
                lines.append(f'{pad}{key}: (type: {tname})')
                lines.append(describe_schema(tschema, indent + 1))
        else:
            req = 'required' if spec.required else f'default {spec.default!r}'
            lines.append(f'{pad}{key}: {spec.allowed()}, {req}. {spec.doc}'.rstrip())
    return '\n'.join(lines)


@dataclass(frozen=True)
class TrajectoryConfig:
    """A sliding reference ``q*(t)`` in V (see the module doc for the types).

    ``settings`` are the ``hybrid_controller``'s own (``uam_control.trajectory
    .TrajectorySettings``, its ``trajectory.*`` parameters) and build the trajectory
    (``TrajectorySettings.build``), so the headless runner and the graph slide along one
    and the same reference.
    """

    settings: TrajectorySettings
    depth_m: float
    _core: Any = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, '_core', self.settings.build(self.depth_m))

    @property
    def type(self) -> str:
        """Return the kind of trajectory: ramp_sine, rectangle or hold."""
        return self.settings.type

    @property
    def duration_s(self) -> float:
        """Return the sliding duration, s (a rectangle's: its laps at its speed)."""
        return self._core.duration_s

    @property
    def params(self) -> Mapping[str, Any]:
        """Return the settings this type reads but its duration (``trajectory.<key>``)."""
        return MappingProxyType({k: getattr(self.settings, k)
                                 for k in TRAJECTORY_FIELDS[self.type] if k != 'duration_s'})

    def sample(self, t_s: float) -> Tuple[Vec3, Vec3, Vec3]:
        """Return ``(q*, q*_dot, q*_ddot)`` at ``t_s`` s into sliding (clamped to the end)."""
        return self._core.sample(t_s)


@dataclass(frozen=True)
class MissionConfig:
    """Stand-off, contact depth, sliding reference and retreat."""

    standoff_m: float
    contact_depth_m: float
    retreat_m: float
    trajectory: TrajectoryConfig
    touch_speed_mps: float = 0.03
    slow_zone_m: float = 0.05
    f_abort_n: float = 0.0


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. Rotations are 3x3 numpy arrays (do not mutate them)."""

    name: str
    description: str
    duration_s: float
    seed: int
    physics_hz: float
    camera_hz: float
    control_hz: float
    camera_delay_frames: int
    disturbance_kind: str
    gust: Optional[GustConfig]
    plant: PlantConfig
    camera: CameraConfig
    tag_center_w: Vec3
    tag_R_w: np.ndarray
    R_v: np.ndarray
    R_v_zyx_rad: Tuple[float, float, float]
    p0_w: Vec3
    yaw0_rad: float
    controller: Mapping[str, Any]
    mission: MissionConfig
    source: str = ''
    realism: RealismConfig = field(default_factory=RealismConfig)
    disturbance_std_n: Optional[Tuple[float, float, float]] = None
    disturbance_tau_s: float = 1.0

    def make_plant(self, seed: Optional[int] = None,
                   disturbance_kind: Optional[str] = None) -> Plant:
        """Return a fresh :class:`Plant` at the start pose with this scenario's disturbance.

        ``plant`` is the model; the plant returned is the real vehicle
        (``uam_sim.world.realism.true_plant_config`` with ``realism`` and the seed).
        """
        s = self.seed if seed is None else int(seed)
        return Plant(true_plant_config(self.plant, self.realism, s), self.p0_w,
                     rot_z(self.yaw0_rad), seed=s,
                     disturbance=self.make_disturbance(s, disturbance_kind))

    def make_disturbance(self, seed: Optional[int] = None,
                         kind: Optional[str] = None) -> Disturbance:
        """Return the disturbance model (kind overridable, e.g. by a CLI flag)."""
        s = self.seed if seed is None else int(seed)
        return Disturbance(self.disturbance_kind if kind is None else kind, seed=s + 1,
                           gust=self.gust, sample_rate_hz=self.control_hz,
                           std_n=self.disturbance_std_n, tau_s=self.disturbance_tau_s)

    def make_camera(self, seed: Optional[int] = None) -> TagCamera:
        """Return the :class:`~uam_sim.world.camera.TagCamera` for the tag of this scenario."""
        s = self.seed if seed is None else int(seed)
        return TagCamera(self.camera, self.tag_center_w, self.tag_R_w, seed=s + 2)

    def p_star_w(self, q_v: np.ndarray) -> Vec3:
        """Return the camera position that the moments ``q_v`` imply: ``p_tag - R_v q``."""
        return self.tag_center_w - self.R_v @ np.asarray(q_v, dtype=float)


def scenario_dirs() -> Tuple[str, ...]:
    """Return the folders searched for ``<name>.yaml``, first found first.

    ``uam_common.share``: the source checkout's config/scenarios, then uam_sim's installed
    ``share/uam_sim/config/scenarios`` (colcon: the ament index; pip: ``sys.prefix``).
    """
    return tuple(str(d) for d in data_dirs('config/scenarios', ('uam_sim',)))


def resolve_scenario_path(name_or_path: str) -> str:
    """Return the file of a scenario name or path.

    Raises:
        ScenarioError: when no such file exists (the message lists the known names).
    """
    if os.path.sep in name_or_path or name_or_path.endswith(('.yaml', '.yml')):
        if os.path.isfile(name_or_path):
            return name_or_path
        raise ScenarioError(f'scenario file {name_or_path!r} does not exist')
    known = []
    for d in scenario_dirs():
        path = os.path.join(d, name_or_path + '.yaml')
        if os.path.isfile(path):
            return path
        known += sorted(f[:-5] for f in os.listdir(d) if f.endswith('.yaml'))
    raise ScenarioError(f'scenario {name_or_path!r} not found; known: {sorted(set(known))}')


def load_scenario(name_or_path: str) -> Scenario:
    """Load and validate a scenario by name (``config/scenarios/<name>.yaml``) or path.

    Raises:
        ScenarioError: for a missing file, bad YAML or any invalid value (message names
            the dotted key and the allowed range).
    """
    path = resolve_scenario_path(name_or_path)
    try:
        with open(path, 'r', encoding='utf-8') as f:
            data = yaml.safe_load(f)
    except yaml.YAMLError as exc:
        raise ScenarioError(f'{path}: not valid YAML: {exc}') from None
    return scenario_from_dict(data, source=path)


def _rot_deg(angles: Tuple[float, float, float]) -> np.ndarray:
    return rot_zyx(*(math.radians(a) for a in angles))


def scenario_from_dict(data: Any, source: str = '<dict>') -> Scenario:
    """Validate a scenario mapping (as loaded from YAML) into a :class:`Scenario`.

    Raises:
        ScenarioError: naming the dotted key and the allowed range.
    """
    v = _section('', SCHEMA, data)
    r = v['rates']
    ratio = r['physics_hz'] / r['control_hz']
    if abs(ratio - round(ratio)) > 1e-9:
        raise ScenarioError(f'rates.physics_hz: {r["physics_hz"]} must be an integer multiple '
                            f'of rates.control_hz = {r["control_hz"]}')
    R_v = _rot_deg(v['virtual_camera']['rot_zyx_deg'])
    yaw0 = math.radians(v['start']['yaw0_deg'])
    R_c = rot_z(yaw0).T @ R_v
    pl = v['plant']
    try:
        surface = SurfaceConfig(**pl['surface'])
    except PlantConfigError as exc:
        raise ScenarioError(f'plant.surface: {exc}') from None
    try:
        plant = PlantConfig(
            mass_kg=pl['mass_kg'], attitude_tau_s=pl['attitude_tau_s'],
            max_thrust_n=pl['max_thrust_n'], max_tilt_rad=pl['max_tilt_rad'],
            physics_rate_hz=r['physics_hz'], tool_offset_b=pl['tool_offset_b'],
            camera_offset_b=pl['camera_offset_b'], R_c=R_c,
            sensor_R_b=_rot_deg(pl['sensor_rot_zyx_deg']), sensor_noise_n=pl['sensor_noise_n'],
            sensor_bias_n=pl['sensor_bias_n'], surface=surface,
            tool_stiffness_n_per_m=pl['tool_stiffness_n_per_m'],
            tool_damping_ns_per_m=pl['tool_damping_ns_per_m'])
    except PlantConfigError as exc:
        raise ScenarioError(f'plant: {exc}') from None
    try:
        cam = dict(v['camera'])
        cam['imaging'] = dict(cam['imaging'] or {}, frame_rate_hz=r['camera_hz'])
        camera = CameraConfig(**cam)
    except CameraConfigError as exc:
        raise ScenarioError(f'camera: {exc}') from None
    gust = None
    if v['disturbance']['gust'] is not None:
        try:
            gust = GustConfig(**v['disturbance']['gust'])
        except DisturbanceError as exc:
            raise ScenarioError(f'disturbance.gust: {exc}') from None
    tag_c = np.asarray(v['tag']['center_w'])
    tag_R = _rot_deg(v['tag']['rot_zyx_deg'])
    n = np.asarray(surface.normal_w)
    off = float(n @ (tag_c - np.asarray(surface.point_w)))
    if abs(off) > 1e-3:
        raise ScenarioError(f'tag.center_w: {tuple(tag_c)} is {off:.4f} m off the surface plane; '
                            'allowed: within 0.001 m of plant.surface')
    if float(tag_R[:, 2] @ n) < 0.999:
        raise ScenarioError('tag.rot_zyx_deg: the tag normal (z axis) must point along '
                            f'plant.surface.normal_w {tuple(n)} (cosine >= 0.999)')
    ms = v['mission']
    try:
        traj = TrajectoryConfig(TrajectorySettings(**ms['trajectory']), ms['contact_depth_m'])
    except ConfigError as exc:
        raise ScenarioError(f'mission.trajectory: {exc}') from None
    mission = MissionConfig(standoff_m=ms['standoff_m'], contact_depth_m=ms['contact_depth_m'],
                            retreat_m=ms['retreat_m'], trajectory=traj,
                            touch_speed_mps=ms['touch_speed_mps'],
                            slow_zone_m=ms['slow_zone_m'], f_abort_n=ms['f_abort_n'])
    try:
        realism = RealismConfig(**(v['realism'] or {}))
    except RealismError as exc:
        raise ScenarioError(f'realism: {exc}') from None
    a = v['virtual_camera']['rot_zyx_deg']
    return Scenario(
        name=v['name'], description=v['description'], duration_s=v['duration_s'],
        seed=v['seed'], physics_hz=r['physics_hz'], camera_hz=r['camera_hz'],
        control_hz=r['control_hz'], camera_delay_frames=v['camera_delay_frames'],
        disturbance_kind=v['disturbance']['kind'], gust=gust, plant=plant, camera=camera,
        tag_center_w=tag_c, tag_R_w=tag_R, R_v=R_v,
        R_v_zyx_rad=tuple(math.radians(x) for x in a), p0_w=np.asarray(v['start']['p0_w']),
        yaw0_rad=yaw0, controller=v['controller'], mission=mission, source=source,
        realism=realism, disturbance_std_n=v['disturbance']['std_n'],
        disturbance_tau_s=v['disturbance']['tau_s'])
