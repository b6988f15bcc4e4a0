"""The JCA file (``--jca JCA.toml``): which targets are on foot and shank.

Schema (TOML; every key but ``offset_*`` and ``[filter]`` required)::

    side = "left"            # or "right": which limb

    [foot]                   # body 1, the thesis's Figure 8 roles
    A = "heel"               # target names as in tracks2d.csv / points3d.csv
    B = "toe"
    C = "lateral_foot"
    width_cm = 7.33          # medial-lateral shoe width at C
    # offset_cm = 3.665      # signed lateral offset d of C (default width / 2)

    [shank]                  # body 2
    D = "shank_low"
    E = "shank_high"
    F = "lateral_shank"
    width_cm = 5.62          # medial-lateral calf width at F
    # offset_cm = 2.81

    [filter]
    cutoff_hz = 10           # optional: the angles' low-pass cut-off

Lengths carry their unit in the key: ``width_mm``, ``width_cm``,
``width_m`` (one per body; the offset may use another). They are converted
to the 3D length unit (the structure's, cm by default). Unknown keys are
rejected by name, missing keys are named, types are checked; every problem
is a :class:`~tracker.errors.ConfigError` naming the file and the key.
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass
from typing import Any

from solver.errors import InputError
from solver.jca import JCAParams
from tracker.errors import ConfigError
from tracker.formats.text import read_user_text

__all__ = ["JCAConfig", "read_jca_toml", "parse_jca_toml", "FOOT_ROLES", "SHANK_ROLES"]

FOOT_ROLES = ("A", "B", "C")
SHANK_ROLES = ("D", "E", "F")
_CM_PER_UNIT = {"mm": 0.1, "cm": 1.0, "m": 100.0}
_SIDES = ("left", "right")


@dataclass(frozen=True)
class JCAConfig:
    """A checked JCA file.

    Attributes
    ----------
    roles : dict of str to str
        Role (``A``…``F``, thesis Figure 8) to target name.
    params : JCAParams
        Widths and offsets in the 3D length unit, and the side.
    cutoff_hz : float or None
        The angles' filter cut-off, Hz; None for the program's default.
    source : str
        The file's path (for messages).
    unit : str
        The length unit of ``params``.
    """

    roles: dict[str, str]
    params: JCAParams
    cutoff_hz: float | None = None
    source: str = "<jca>"
    unit: str = "cm"

    @property
    def foot_targets(self) -> tuple[str, str, str]:
        """Target names of A, B, C."""
        return tuple(self.roles[r] for r in FOOT_ROLES)

    @property
    def shank_targets(self) -> tuple[str, str, str]:
        """Target names of D, E, F."""
        return tuple(self.roles[r] for r in SHANK_ROLES)


def _number(source: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{source}: {key} = {value!r} is not a number; write e.g. {key} = 7.33")
    return float(value)


def _length(source: str, table: dict, section: str, stem: str, to_unit: str, required: bool) -> float | None:
    """The one ``<stem>_<unit>`` key of ``table``, converted to ``to_unit``."""
    keys = [f"{stem}_{u}" for u in _CM_PER_UNIT if f"{stem}_{u}" in table]
    if len(keys) > 1:
        raise ConfigError(f"{source}: [{section}] has {', '.join(keys)}; give the {stem} once")
    if not keys:
        if required:
            raise ConfigError(
                f"{source}: [{section}] lacks {stem}_cm (or {stem}_mm, {stem}_m); add the measured {stem}"
            )
        return None
    key = keys[0]
    value = _number(source, f"[{section}] {key}", table[key])
    unit = key.rsplit("_", 1)[1]
    return value * _CM_PER_UNIT[unit] / _CM_PER_UNIT[to_unit]


def _body(source: str, document: dict, section: str, roles: tuple[str, ...], to_unit: str):
    table = document.get(section)
    if table is None:
        raise ConfigError(f"{source}: no [{section}] table; add it with {', '.join(roles)} and width_cm")
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: {section} must be a table [{section}], not a value")
    allowed = set(roles) | {f"{stem}_{u}" for stem in ("width", "offset") for u in _CM_PER_UNIT}
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(
            f"{source}: unknown key {unknown[0]!r} in [{section}]; allowed: "
            f"{', '.join(roles)}, width_cm, offset_cm (or _mm, _m)"
        )
    names = {}
    for role in roles:
        if role not in table:
            raise ConfigError(f"{source}: [{section}] lacks {role}; name the target in role {role}")
        value = table[role]
        if not isinstance(value, str) or not value.strip():
            raise ConfigError(f"{source}: [{section}] {role} = {value!r}; write the target's name in quotes")
        names[role] = value.strip()
    width = _length(source, table, section, "width", to_unit, required=True)
    if not width > 0:
        raise ConfigError(f"{source}: [{section}] width must be positive; measure it")
    offset = _length(source, table, section, "offset", to_unit, required=False)
    return names, width, offset


def parse_jca_toml(text: str, source: str = "<jca>", length_unit: str = "cm") -> JCAConfig:
    """Check the text of a JCA file and build a :class:`JCAConfig`.

    Parameters
    ----------
    text : str
        TOML text (schema in the module notes).
    source : str
        File name for messages.
    length_unit : {"mm", "cm", "m"}
        The 3D length unit the widths are converted to (the structure's).

    Raises
    ------
    ConfigError
        Invalid TOML, an unknown or missing key, a wrong type, the same
        target in two roles.
    """
    if length_unit not in _CM_PER_UNIT:
        raise ConfigError(f"JCA length unit {length_unit!r} is not one of {', '.join(_CM_PER_UNIT)}")
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{source}: not valid TOML ({err}); fix the syntax") from None
    unknown = sorted(set(document) - {"side", "foot", "shank", "filter"})
    if unknown:
        raise ConfigError(f"{source}: unknown key {unknown[0]!r}; allowed: side, [foot], [shank], [filter]")
    if "side" not in document:
        raise ConfigError(f'{source}: lacks side; add side = "left" or side = "right"')
    side = document["side"]
    if side not in _SIDES:
        raise ConfigError(f'{source}: side = {side!r}; write side = "left" or side = "right"')
    foot, foot_width, foot_offset = _body(source, document, "foot", FOOT_ROLES, length_unit)
    shank, shank_width, shank_offset = _body(source, document, "shank", SHANK_ROLES, length_unit)
    roles = {**foot, **shank}
    seen: dict[str, str] = {}
    for role, name in roles.items():
        if name in seen:
            raise ConfigError(
                f"{source}: target {name!r} is in roles {seen[name]} and {role}; each role needs its own target"
            )
        seen[name] = role

    cutoff = None
    filter_table = document.get("filter", {})
    if not isinstance(filter_table, dict):
        raise ConfigError(f"{source}: filter must be a table [filter], not a value")
    unknown = sorted(set(filter_table) - {"cutoff_hz"})
    if unknown:
        raise ConfigError(f"{source}: unknown key {unknown[0]!r} in [filter]; allowed: cutoff_hz")
    if "cutoff_hz" in filter_table:
        cutoff = _number(source, "[filter] cutoff_hz", filter_table["cutoff_hz"])
        if not cutoff > 0:
            raise ConfigError(f"{source}: [filter] cutoff_hz = {cutoff:g}; the cut-off must be positive (Hz)")
    try:
        params = JCAParams(
            foot_width=foot_width, shank_width=shank_width,
            foot_offset=foot_offset, shank_offset=shank_offset, side=side,
        )
    except InputError as err:
        raise ConfigError(f"{source}: {err}") from None
    return JCAConfig(roles=roles, params=params, cutoff_hz=cutoff, source=source, unit=length_unit)


def read_jca_toml(path: str | os.PathLike[str], length_unit: str = "cm") -> JCAConfig:
    """Read and check a JCA file (see :func:`parse_jca_toml`).

    Raises
    ------
    ConfigError
        Also when the file cannot be read.
    """
    text = read_user_text(path, what="JCA file", option="--jca", expected="a TOML file", error=ConfigError)
    return parse_jca_toml(text, source=str(path), length_unit=length_unit)
