"""One declaration per setting (pure: no rclpy).

A core's settings are a frozen dataclass whose fields are made with :func:`setting`: the
field carries its default, unit, range, description and whether it may change at run time.
``__post_init__`` calls :func:`validate`, which checks every field against that metadata and
raises ``ConfigError`` naming the field, the value and the allowed range. From the same
fields are derived:

- :func:`param_table`: the node parameter table (``name: (default, description with unit,
  (lo, hi) or None, read_only)``, the input of ``uam_common.ros.node.declare_table``;
  ``read_only = not tunable``);
- :func:`params_of`: the flat parameter values of an instance, :func:`from_params` the
  instance of flat parameter values;
- :func:`check_params_file`: a params file key that no node declares is an error naming the
  file and the key;
- the scenario schema fields that map to a core setting (``uam_sim.world.scenario`` builds
  its ``Field`` from :func:`spec_of`).

Kinds: ``float``, ``int``, ``bool``, ``str``, ``vec`` (``size`` finite numbers, stored as a
tuple of floats, a list in ROS) and ``other`` (checked by the dataclass itself, e.g. a
rotation matrix whose parameter is three angles: ``param`` and ``param_default`` name it).
A nested settings dataclass (:func:`settings_group`) is flattened into the parameter table.
"""

from dataclasses import dataclass, field, fields, is_dataclass, MISSING, replace
import math
import numbers
from typing import Any, Callable, Dict, Iterable, Iterator, Mapping, Optional, Tuple, Type

from .errors import ConfigError

__all__ = ['MISSING', 'Setting', 'setting', 'settings_group', 'same_as', 'spec_of',
           'default_of', 'validate', 'param_table', 'param_names', 'tunable_names',
           'params_of', 'from_params', 'check_params_file', 'is_settings', 'ParamSpec']

SETTING = 'uam_setting'
GROUP = 'uam_settings_group'

# name: (default, description, (lo, hi) or None, read_only) -- uam_common.ros.node.ParamTable
ParamSpec = Tuple[Any, str, Optional[Tuple[float, float]], bool]


@dataclass(frozen=True)
class Setting:
    """The metadata of one setting (see :func:`setting`)."""

    kind: str
    lo: Optional[float] = None
    hi: Optional[float] = None
    unit: str = ''
    doc: str = ''
    tunable: bool = False
    size: int = 0
    choices: Tuple[str, ...] = ()
    param: Optional[str] = None          # ROS parameter name when it differs from the field
    param_default: Any = None            # ROS default when the field's representation differs
    ros: bool = True                     # False: not a node parameter
    optional: bool = False               # None is allowed (and means: not given)

    @property
    def bounds(self) -> Optional[Tuple[float, float]]:
        """Return ``(lo, hi)`` (infinite ends where unset), or None without a range."""
        if self.lo is None and self.hi is None:
            return None
        return (-math.inf if self.lo is None else self.lo,
                math.inf if self.hi is None else self.hi)

    def description(self) -> str:
        """Return the description with its unit (``'UAM mass m, kg'``)."""
        return f'{self.doc}, {self.unit}' if self.unit else self.doc

    def allowed(self) -> str:
        """Return the allowed values as text for error messages."""
        if self.choices:
            return f'one of {", ".join(self.choices)}'
        b = self.bounds
        return 'finite' if b is None else f'[{b[0]}, {b[1]}]'


def _kind_of(default: Any) -> str:
    if isinstance(default, bool):
        return 'bool'
    if isinstance(default, int):
        return 'int'
    if isinstance(default, float):
        return 'float'
    if isinstance(default, str):
        return 'str'
    if isinstance(default, (tuple, list)):
        return 'vec'
    raise TypeError(f'setting(): give kind= for default {default!r}')


def setting(default: Any = MISSING, *, lo: Optional[float] = None, hi: Optional[float] = None,
            unit: str = '', doc: str = '', tunable: bool = False, kind: Optional[str] = None,
            size: Optional[int] = None, choices: Tuple[str, ...] = (),
            param: Optional[str] = None, param_default: Any = None, ros: bool = True,
            optional: bool = False) -> Any:
    """Return a dataclass field carrying one setting's default, unit, range and description.

    Args:
        default: the default (MISSING: required). A list/tuple default is stored as a tuple.
        lo, hi: the closed allowed range (numbers and each vector element).
        unit: the unit, appended to the description (``'s'``, ``'N'``, ``'1/s'``).
        doc: what the setting means.
        tunable: may change at run time (the ROS parameter is then not read-only).
        kind: float | int | bool | str | vec | other (default: from the default's type).
        size: the length of a ``vec`` (default: the default's length).
        choices: the allowed strings of a ``str`` setting.
        param, param_default: the ROS parameter's name and default when they differ from
            the field's (a rotation matrix given as three angles).
        ros: False for a setting that is not a node parameter.
        optional: None is a valid value (not given: the owner picks its meaning); give
            ``kind`` when the default is None.
    """
    k = kind or _kind_of(default)
    if k == 'vec' and size is None:
        size = len(default)
    meta = Setting(kind=k, lo=lo, hi=hi, unit=unit, doc=doc, tunable=tunable,
                   size=size or 0, choices=tuple(choices), param=param,
                   param_default=param_default, ros=ros, optional=optional)
    md = {SETTING: meta}
    if default is MISSING:
        return field(metadata=md)
    if isinstance(default, list):
        default = tuple(default)
    return field(default=default, metadata=md)


def settings_group(cls: Type[Any]) -> Any:
    """Return a field holding a nested settings dataclass (flattened in the parameter table)."""
    return field(default_factory=cls, metadata={GROUP: cls})


def same_as(cls: Type[Any], name: str, default: Any = None, **changes: Any) -> Any:
    """Return a field declared like field ``name`` of ``cls`` (its range, unit, doc, default).

    For a core that takes a value declared elsewhere (the vehicle mass of
    ``uam_common.vehicle.VehicleSettings``): ``changes`` replace parts of the metadata
    (``ros=False``: not a parameter of this class's table); ``default=MISSING`` makes the
    field required.
    """
    meta = replace(spec_of(cls, name), **changes)
    if default is None:
        default = default_of(cls, name)
    md = {SETTING: meta}
    return field(metadata=md) if default is MISSING else field(default=default, metadata=md)


def spec_of(cls: Type[Any], name: str) -> Setting:
    """Return the :class:`Setting` of field ``name`` of ``cls``."""
    for f in fields(cls):
        if f.name == name and SETTING in f.metadata:
            return f.metadata[SETTING]
    raise KeyError(f'{cls.__name__} has no setting {name!r}')


def default_of(cls: Type[Any], name: str) -> Any:
    """Return the default of field ``name`` of ``cls``."""
    for f in fields(cls):
        if f.name == name:
            if f.default is not MISSING:
                return f.default
            if f.default_factory is not MISSING:
                return f.default_factory()
    raise KeyError(f'{cls.__name__} has no default for {name!r}')


def _check_number(name: str, value: Any, s: Setting, integer: bool) -> None:
    if integer and (isinstance(value, bool) or not isinstance(value, numbers.Integral)):
        raise ConfigError(f'{name} = {value!r} must be an integer in {s.allowed()}')
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise ConfigError(f'{name} = {value!r} is not a number') from None
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(f'{name} = {value!r} must be finite')
    b = s.bounds
    if b is not None and not b[0] <= v <= b[1]:
        raise ConfigError(f'{name} = {value!r} is outside the allowed range [{b[0]}, {b[1]}]')


def validate(instance: Any, error: Type[ConfigError] = ConfigError) -> None:
    """Check every setting of a frozen dataclass ``instance``; normalise vectors to tuples.

    Raises:
        ConfigError (or ``error``): naming the field, the value and the allowed range.
    """
    try:
        for f in fields(instance):
            s = f.metadata.get(SETTING)
            if s is None:
                continue
            value = getattr(instance, f.name)
            if value is None and s.optional:
                continue
            if s.kind == 'float':
                _check_number(f.name, value, s, False)
                object.__setattr__(instance, f.name, float(value))
            elif s.kind == 'int':
                _check_number(f.name, value, s, True)
            elif s.kind == 'bool':
                object.__setattr__(instance, f.name, bool(value))
            elif s.kind == 'str':
                if not isinstance(value, str):
                    raise ConfigError(f'{f.name} = {value!r} must be a string')
                if s.choices and value not in s.choices:
                    raise ConfigError(f'{f.name} = {value!r} must be one of '
                                      f'{", ".join(s.choices)}')
            elif s.kind == 'vec':
                try:
                    items = [float(v) for v in value]
                except (TypeError, ValueError):
                    raise ConfigError(f'{f.name} = {value!r} must be {s.size} numbers') from None
                if len(items) != s.size:
                    raise ConfigError(f'{f.name} = {value!r} must be {s.size} numbers')
                for i, v in enumerate(items):
                    _check_number(f'{f.name}[{i}]', v, s, False)
                object.__setattr__(instance, f.name, tuple(items))
    except ConfigError as exc:
        if error is ConfigError:
            raise
        raise error(str(exc)) from None


def _walk(cls: Type[Any]) -> Iterator[Tuple[str, Any, Setting]]:
    """Yield ``(parameter name, field name path, Setting)`` of every ROS setting of ``cls``."""
    for f in fields(cls):
        if GROUP in f.metadata:
            for pname, path, s in _walk(f.metadata[GROUP]):
                yield pname, (f.name,) + path, s
            continue
        s = f.metadata.get(SETTING)
        if s is None or not s.ros:
            continue
        yield s.param or f.name, (f.name,), s


def _param_value(value: Any, s: Setting) -> Any:
    if s.kind == 'vec':
        return [float(v) for v in value]
    if s.kind == 'float':
        return float(value)
    return value


def param_table(cls: Type[Any], exclude: Iterable[str] = ()) -> Dict[str, ParamSpec]:
    """Return the node parameter table of the settings dataclass ``cls``.

    Args:
        cls: a dataclass made with :func:`setting` (nested groups are flattened).
        exclude: parameter names left out (declared elsewhere).
    """
    skip = set(exclude)
    out: Dict[str, ParamSpec] = {}
    for pname, path, s in _walk(cls):
        if pname in skip:
            continue
        owner = cls
        for part in path[:-1]:
            owner = next(f.metadata[GROUP] for f in fields(owner) if f.name == part)
        default = s.param_default if s.param_default is not None else \
            _param_value(default_of(owner, path[-1]), s)
        bounds = s.bounds if s.kind in ('float', 'int') else None
        out[pname] = (default, s.description(), bounds, not s.tunable)
    return out


def param_names(cls: Type[Any]) -> Dict[str, str]:
    """Return ``{field name: parameter name}`` of the settings of ``cls`` whose names differ."""
    return {path[-1]: pname for pname, path, _ in _walk(cls) if pname != path[-1]}


def tunable_names(cls: Type[Any]) -> Tuple[str, ...]:
    """Return the parameter names of the settings of ``cls`` that may change at run time."""
    return tuple(pname for pname, _, s in _walk(cls) if s.tunable)


def params_of(instance: Any) -> Dict[str, Any]:
    """Return the flat parameter values of a settings instance (``param`` fields left out)."""
    out: Dict[str, Any] = {}
    for pname, path, s in _walk(type(instance)):
        if s.param is not None:
            continue
        value = instance
        for part in path:
            value = getattr(value, part)
        out[pname] = _param_value(value, s)
    return out


def from_params(cls: Type[Any], values: Mapping[str, Any], **extra: Any) -> Any:
    """Return ``cls`` built from flat parameter values (missing ones keep the defaults).

    Every ROS setting of ``cls`` (nested groups included) is read under its parameter name;
    a ``kind='other'`` setting (a matrix given as angles) must come through ``extra``, which
    also gives fields that are not parameters.

    Raises:
        ConfigError (the class's own subclass): from the class's validation.
    """
    kwargs: Dict[str, Any] = {}
    for f in fields(cls):
        if GROUP in f.metadata:
            kwargs[f.name] = from_params(f.metadata[GROUP], values)
            continue
        s = f.metadata.get(SETTING)
        if s is None or not s.ros or s.kind == 'other':
            continue
        pname = s.param or f.name
        if pname in values:
            kwargs[f.name] = values[pname]
    kwargs.update(extra)
    return cls(**kwargs)


def _flat(params: Mapping[str, Any], prefix: str = '') -> Iterator[str]:
    """Yield the dotted names of a nested ``ros__parameters`` mapping (``trajectory.type``)."""
    for key, value in params.items():
        if isinstance(value, Mapping):
            yield from _flat(value, f'{prefix}{key}.')
        else:
            yield f'{prefix}{key}'


def node_section(node: str) -> str:
    """Return the params-file section of node ``node`` in any namespace: ``/**/<node>``.

    rcl matches a plain ``<node>:`` section only in the root namespace: under
    ``-r __ns:=/uav1`` (a launch namespace) its values would be silently ignored. The
    project's params files therefore name their node as ``/**/<node>``.
    """
    return f'/**/{node}'


def find_node_parameters(data: Any, node: str) -> Optional[Mapping[str, Any]]:
    """Return the ``ros__parameters`` of ``node`` in a parsed params file, or None.

    The section may be ``/**/<node>`` (the project's files), ``<node>`` or ``/<node>``.
    """
    if not isinstance(data, Mapping):
        return None
    for key in (node_section(node), node, f'/{node}'):
        body = data.get(key)
        if isinstance(body, Mapping) and 'ros__parameters' in body:
            return body['ros__parameters'] or {}
    return None


def check_params_file(path: str, data: Any, declared: Callable[[str], Optional[Iterable[str]]]
                      ) -> None:
    """Check a ROS params file's content: every key of every node must be declared.

    Args:
        path: the file (for the message).
        data: its parsed YAML (``{node: {ros__parameters: {...}}}``; nested mappings are
            dotted names).
        declared: node name (``/**`` for the wildcard) -> its declared parameter names, or
            None for a node this check does not know (then its keys are not checked).

    Raises:
        ConfigError: naming the file, the node and the key nothing declares.
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f'{path}: must be a mapping of node name -> ros__parameters')
    for node, body in data.items():
        if not isinstance(body, Mapping) or set(body) != {'ros__parameters'}:
            raise ConfigError(f'{path}: {node}: must hold exactly ros__parameters')
        names = declared(str(node))
        if names is None:
            continue
        known = set(names)
        params = body['ros__parameters'] or {}
        if not isinstance(params, Mapping):
            raise ConfigError(f'{path}: {node}: ros__parameters must be a mapping')
        for key in _flat(params):
            if key not in known:
                raise ConfigError(f'{path}: {node}: parameter {key!r} is declared by no '
                                  f'node that reads this file (a typo or a removed setting)')


def is_settings(cls: Any) -> bool:
    """Return True when ``cls`` is a dataclass with at least one :func:`setting` field."""
    return is_dataclass(cls) and any(SETTING in f.metadata or GROUP in f.metadata
                                     for f in fields(cls))
