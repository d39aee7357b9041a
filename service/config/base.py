"""Shared configuration machinery: strict models, unit-aware angle fields, YAML loading.

Every model forbids unknown keys and is immutable. `load_yaml_model` turns any failure into a
`ConfigError` whose message names the file, the dotted key and the reason, before anything moves.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Annotated, Any, Self, TypeVar

import yaml
from pydantic import BaseModel, BeforeValidator, ConfigDict, ValidationError, ValidationInfo, model_validator

from service.errors import ConfigError

M = TypeVar("M", bound=BaseModel)


class StrictModel(BaseModel):
    """Base of every configuration model: unknown keys are errors, instances are frozen.

    No number anywhere in a model may be NaN (inf stays possible where a field allows it, e.g.
    "no limit").
    """

    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)

    @model_validator(mode="after")
    def _no_nan(self) -> Self:
        for name in type(self).model_fields:
            if _has_nan(getattr(self, name)):
                raise ValueError(f"{name}: NaN is not a valid value")
        return self


def _has_nan(value: Any) -> bool:
    """True if ``value`` is NaN or a (nested) list/tuple/dict holding a NaN."""
    if isinstance(value, float):
        return math.isnan(value)
    if isinstance(value, list | tuple):
        return any(_has_nan(v) for v in value)
    if isinstance(value, dict):
        return any(_has_nan(v) for v in value.values())
    return False


def _to_radians(value: Any) -> Any:
    """Accept radians as plain numbers, or ``{deg: x}`` / ``{rad: x}`` with scalars or lists."""
    if isinstance(value, dict):
        if set(value) == {"deg"}:
            inner = value["deg"]
            try:
                if isinstance(inner, list):
                    return [math.radians(float(v)) for v in inner]
                return math.radians(float(inner))
            except (TypeError, ValueError):
                raise ValueError(f"deg: expected a number or a list of numbers, got {inner!r}") from None
        if set(value) == {"rad"}:
            return value["rad"]
        raise ValueError(
            f"angle must be a number (rad) or {{deg: ...}} / {{rad: ...}}, got keys {sorted(value)}"
        )
    return value


Angle = Annotated[float, BeforeValidator(_to_radians)]
"""A scalar angle [rad]; YAML may write ``{deg: 30}``."""

AngleList = Annotated[list[float], BeforeValidator(_to_radians)]
"""A list of angles [rad]; YAML may write ``{deg: [..]}``."""


def resolve_file(value: Any, info: ValidationInfo, what: str) -> Any:
    """Resolve a relative path against the YAML file's folder and require the file to exist.

    The body of every path field validator; ``what`` names the file in the error message
    (e.g. ``"URDF file"``).
    """
    if isinstance(value, str | Path):
        path = Path(value)
        base = (info.context or {}).get("base_dir")
        if not path.is_absolute() and base is not None:
            path = Path(base) / path
        if not path.is_file():
            raise ValueError(f"{what} not found: {path}")
        return path
    return value


def _format_loc(loc: tuple[int | str, ...]) -> str:
    parts: list[str] = []
    for item in loc:
        if isinstance(item, int):
            parts.append(f"[{item}]")
        else:
            parts.append(("." if parts else "") + item)
    return "".join(parts) or "<root>"


def format_validation_error(path: Path | str, err: ValidationError) -> str:
    """Render a pydantic error as ``file: key: reason`` lines."""
    lines = []
    for e in err.errors():
        loc = tuple(x for x in e["loc"] if not (isinstance(x, str) and x.startswith("function-")))
        reason = e["msg"]
        if e["type"] == "extra_forbidden":
            reason = "unknown key"
        lines.append(f"{path}: {_format_loc(loc)}: {reason}")
    return "\n".join(lines)


def read_yaml(path: Path) -> dict[str, Any]:
    """Read a YAML mapping from ``path``.

    Raises:
        ConfigError: The file is missing, unreadable, not YAML or not a mapping.
    """
    if not path.is_file():
        raise ConfigError(f"{path}: <file>: file not found")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: <file>: not valid YAML ({exc})") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: <root>: expected a mapping, got {type(data).__name__}")
    return data


def validate_model(path: Path | str, data: dict[str, Any], model: type[M], **context: Any) -> M:
    """Validate an already-read mapping as if it came from the YAML file ``path``.

    Raises:
        ConfigError: Naming the file, the key and the reason.
    """
    path = Path(path)
    ctx = {"base_dir": path.resolve().parent, "file": path, **context}
    try:
        return model.model_validate(data, context=ctx)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(path, exc)) from exc
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc


_INDEX = re.compile(r"^([^\[\]]+)((?:\[\d+\])*)$")


def set_dotted(data: dict[str, Any], key: str, value: Any, *, where: str = "overrides") -> None:
    """Set ``data[a][b][i]... = value`` for a dotted key such as ``controller.tasks[0].stiffness``.

    Intermediate mappings are created when missing; list indices must exist.

    Raises:
        ConfigError: If the key is malformed or walks through something that is not a mapping/list.
    """
    parts = key.split(".")
    node: Any = data
    for n, part in enumerate(parts):
        m = _INDEX.match(part)
        if m is None:
            raise ConfigError(f"{where}: {key}: malformed key part {part!r}")
        name, idx = m.group(1), [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
        last = n == len(parts) - 1
        if not isinstance(node, dict):
            raise ConfigError(f"{where}: {key}: {part!r} is inside a {type(node).__name__}, not a mapping")
        if last and not idx:
            node[name] = value
            return
        node = node.setdefault(name, {} if idx == [] else node.get(name))
        for j, i in enumerate(idx):
            if not isinstance(node, list) or i >= len(node):
                raise ConfigError(f"{where}: {key}: index [{i}] does not exist")
            if last and j == len(idx) - 1:
                node[i] = value
                return
            node = node[i]


def load_yaml_model(path: Path | str, model: type[M], **context: Any) -> M:
    """Load and validate a YAML file into ``model``.

    Args:
        path: The YAML file.
        model: The pydantic model class.
        **context: Passed to validators as validation context; ``base_dir`` (the file's folder)
            is always set so relative paths resolve against the file.

    Returns:
        The validated, frozen model.

    Raises:
        ConfigError: Naming the file, the key and the reason.
    """
    path = Path(path)
    return validate_model(path, read_yaml(path), model, **context)
