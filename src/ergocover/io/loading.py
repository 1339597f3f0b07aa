"""Loading scenarios: YAML files, the built-in scenarios, ``--set`` overrides, validation.

``load_scenario`` accepts a built-in name or a YAML path; every problem is reported as one
:class:`~ergocover.core.errors.ScenarioError` naming the file, the field, the reason and the fix
(see ``docs/errors.md``). YAML is read with a loader that refuses duplicate keys, which plain
YAML would resolve silently by keeping the last one.
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable, Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pydantic import ValidationError

from ergocover.core.errors import ScenarioError
from ergocover.io.checks import check_scenario
from ergocover.io.messages import format_validation_error
from ergocover.io.schema import DomainSpec, Scenario
from ergocover.io.world import scenario_map


class DuplicateKeyError(yaml.YAMLError):
    """A key given twice in one YAML mapping.

    Parameters
    ----------
    key
        The repeated key.
    line
        Line (1-based) of the second occurrence.
    first_line
        Line (1-based) of the first occurrence.
    """

    def __init__(self, key: Any, line: int, first_line: int) -> None:
        super().__init__(f"duplicate key {key!r} at line {line} (first at line {first_line})")
        self.key = key
        self.line = line
        self.first_line = first_line


class _UniqueKeyLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that raises :class:`DuplicateKeyError` on a repeated mapping key."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Hashable, int] = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue  # '<<' merges may override keys on purpose
            key = self.construct_object(key_node, deep=deep)
            if not isinstance(key, Hashable):
                continue  # the base class reports unhashable keys
            line = key_node.start_mark.line + 1
            if key in seen:
                raise DuplicateKeyError(key, line, seen[key])
            seen[key] = line
        return super().construct_mapping(node, deep)


def parse_yaml(text: str) -> Any:
    """Parse YAML text (safe tags only), refusing duplicate keys.

    Parameters
    ----------
    text
        The YAML document.

    Returns
    -------
    Any
        The parsed document.

    Raises
    ------
    DuplicateKeyError
        If a mapping repeats a key.
    yaml.YAMLError
        On a syntax error.
    """
    return yaml.load(text, Loader=_UniqueKeyLoader)  # a SafeLoader subclass: safe tags only


# ---------------------------------------------------------------------------- built-ins
def builtin_dir() -> Path:
    """Folder of the built-in scenario files.

    Returns
    -------
    pathlib.Path
        The folder holding ``<name>.yaml`` for every built-in scenario.
    """
    return Path(str(resources.files("ergocover.io") / "builtin"))


def builtin_names() -> list[str]:
    """Names of the built-in scenarios.

    Returns
    -------
    list of str
        The names, sorted.
    """
    return sorted(p.stem for p in builtin_dir().glob("*.yaml"))


def builtin_descriptions() -> dict[str, str]:
    """One-line description of each built-in scenario.

    Returns
    -------
    dict of str to str
        Name to the first sentence of its ``description`` (wrapped lines joined), in sorted
        order of the names.
    """
    out = {}
    for name in builtin_names():
        data = parse_yaml((builtin_dir() / f"{name}.yaml").read_text())
        text = " ".join(str(data.get("description", "")).split())
        end = text.find(". ")
        out[name] = text if end < 0 else text[: end + 1]
    return out


# ---------------------------------------------------------------------------- files
def read_yaml(path: Path) -> Any:
    """Parse a YAML file; every problem becomes a :class:`ScenarioError` naming the file.

    Parameters
    ----------
    path
        The file.

    Returns
    -------
    Any
        The parsed document.

    Raises
    ------
    ScenarioError
        If the file is missing, a folder, unreadable or empty, has a syntax error (with its
        line and column) or repeats a key (with both lines).
    """
    if not path.exists():
        names = ", ".join(builtin_names())
        raise ScenarioError(
            f"{path}: no such file, and not a built-in scenario (built-ins: {names})"
        )
    if path.is_dir():
        raise ScenarioError(f"{path}: is a directory, expected a YAML scenario file")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise ScenarioError(f"{path}: cannot be read ({err})") from None
    if not text.strip():
        raise ScenarioError(f"{path}: the file is empty; see `ergocover scenarios --show`")
    try:
        return parse_yaml(text)
    except DuplicateKeyError as err:
        raise ScenarioError(
            f"{path}: duplicate key {str(err.key)!r} at line {err.line} (already given at line "
            f"{err.first_line}); YAML would silently keep only the last one, so merge the two "
            "or remove one"
        ) from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(err, "problem", None) or str(err)
        if isinstance(err, yaml.reader.ReaderError):  # a control character: not text at all
            char = f"#x{err.character:04x}" if isinstance(err.character, int) else "a byte"
            where = f" at character {err.position + 1}"
            problem = f"unacceptable character {char} ({err.reason}); is it a text file?"
        raise ScenarioError(f"{path}: YAML syntax error{where}: {problem}") from None


def load_scenario_dict(name_or_path: str | Path) -> tuple[dict[str, Any], str, Path | None]:
    """The raw dictionary of a built-in name or a YAML path.

    A file without a ``name`` is named after the file, so that messages, titles and the
    default output folder say which file it was.

    Parameters
    ----------
    name_or_path
        A built-in name (see :func:`builtin_names`) or the path of a YAML file.

    Returns
    -------
    data : dict
        The parsed scenario, not validated.
    source : str
        The label of messages: the built-in name or the path.
    base : pathlib.Path or None
        The file's folder (relative density paths are resolved against it); ``None`` for a
        built-in.
    """
    text = str(name_or_path)
    if text in builtin_names():
        path = builtin_dir() / f"{text}.yaml"
        return dict(read_yaml(path)), text, None
    path = Path(text)
    data = read_yaml(path)
    if data is None:
        raise ScenarioError(f"{path}: the file has no content")
    if not isinstance(data, Mapping):
        raise ScenarioError(f"{path}: a scenario must be a mapping, got {type(data).__name__}")
    out = dict(data)
    out.setdefault("name", path.name)
    return out, str(path), path.parent


def apply_overrides(data: dict[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    """Apply ``key.sub=value`` overrides (values parsed as YAML, list items by index).

    Parameters
    ----------
    data
        The raw scenario; not modified.
    overrides
        Items ``dotted.key=value``; a number in the key indexes a list (``obstacles.0.radius``).

    Returns
    -------
    dict
        A deep copy of ``data`` with the overrides applied in order.

    Raises
    ------
    ScenarioError
        If an item has no ``=``, an index is out of range, a key descends into a value, or a
        value repeats a key.
    """
    out: dict[str, Any] = yaml.safe_load(yaml.safe_dump(data))
    for item in overrides:
        if "=" not in item:
            raise ScenarioError(f"--set {item!r}: expected key=value, e.g. simulation.duration=1")
        key, raw = item.split("=", 1)
        try:
            value = parse_yaml(raw)
        except DuplicateKeyError as err:
            raise ScenarioError(
                f"--set {key}: the value repeats the key {str(err.key)!r}"
            ) from None
        except yaml.YAMLError:
            value = raw
        parts = key.strip().split(".")
        node: Any = out
        for i, part in enumerate(parts):
            last = i == len(parts) - 1
            if isinstance(node, list):
                try:
                    idx = int(part)
                    node[idx]
                except (ValueError, IndexError):
                    raise ScenarioError(
                        f"--set {key}: '{part}' is not a valid index of a list of {len(node)}"
                    ) from None
                if last:
                    node[idx] = value
                else:
                    node = node[idx]
            elif isinstance(node, dict):
                if last:
                    node[part] = value
                else:
                    node = node.setdefault(part, {})
            else:
                raise ScenarioError(f"--set {key}: '{part}' is inside a value, not a section")
    return out


# ---------------------------------------------------------------------------- validation
def scenario_from_dict(data: Any, source: str = "scenario") -> Scenario:
    """Validate a plain dictionary: the schema, then the checks across fields.

    Parameters
    ----------
    data
        The raw scenario (as parsed from YAML).
    source
        The label of messages (a file path or built-in name).

    Returns
    -------
    Scenario
        The validated scenario.

    Raises
    ------
    ScenarioError
        With every problem found, one per line.
    """
    if data is None:
        raise ScenarioError(f"{source}: the scenario is empty")
    if not isinstance(data, Mapping):
        raise ScenarioError(
            f"{source}: a scenario must be a mapping of keys (domain, agents, ...), "
            f"got {type(data).__name__}"
        )
    try:
        s = Scenario.model_validate(dict(data))
    except ValidationError as err:
        raise ScenarioError(format_validation_error(err, source)) from None
    except (TypeError, ValueError, RecursionError) as err:
        raise ScenarioError(f"{source}: invalid scenario: {err}") from None
    if s.map is not None:
        s = _domain_from_map(s, "domain" in data, source)
    check_scenario(s, source)
    return s


def _domain_from_map(s: Scenario, given: bool, source: str) -> Scenario:
    """The scenario with the map's extent as its domain (a given domain must agree)."""
    assert s.map is not None
    try:
        grid = scenario_map(s.map)
    except ScenarioError as err:
        raise ScenarioError(f"{source}: {err}") from None
    lengths = [float(v) for v in grid.lengths]
    if given and not np.allclose(s.domain.lengths, lengths, rtol=1e-12, atol=0.0):
        raise ScenarioError(
            f"{source}: domain.lengths {s.domain.lengths} disagree with the map's extent "
            f"{lengths} ({grid.shape[0]} x {grid.shape[1]} cells of {grid.resolution:g}); the "
            "map sets the domain, so remove the domain section"
        )
    try:
        domain = DomainSpec(lengths=lengths)
    except ValidationError as err:
        raise ScenarioError(format_validation_error(err, f"{source}: map")) from None
    return s.model_copy(update={"domain": domain})


def load_scenario(
    name_or_path: str | Path, overrides: Iterable[str] = (), seed: int | None = None
) -> Scenario:
    """Load, override and validate a scenario.

    Parameters
    ----------
    name_or_path
        A built-in name or the path of a YAML file.
    overrides
        ``key=value`` items as for ``--set`` (see :func:`apply_overrides`).
    seed
        Sets ``simulation.seed`` (after the overrides).

    Returns
    -------
    Scenario
        The validated scenario; relative density file paths are made absolute.

    Raises
    ------
    ScenarioError
        With the file and every problem found.

    Examples
    --------
    >>> s = load_scenario("paper-fig3", ["simulation.duration=1"])
    >>> s.simulation.steps, s.agents.n_agents
    (1000, 4)
    """
    data, source, base = load_scenario_dict(name_or_path)
    ov = list(overrides)
    if seed is not None:
        ov.append(f"simulation.seed={int(seed)}")
    data = apply_overrides(data, ov)
    if base is not None:
        _resolve_paths(
            data.get("target", {}).get("density") if isinstance(data.get("target"), dict) else None,
            base,
        )
    m = data.get("map")
    if isinstance(m, dict) and isinstance(m.get("path"), str) and not Path(m["path"]).is_absolute():
        # a map file sits next to its scenario (built-ins: in the package)
        m["path"] = str(((base if base is not None else builtin_dir()) / m["path"]).resolve())
    return scenario_from_dict(data, source)


def _resolve_paths(spec: Any, base: Path) -> None:
    """Make the relative paths of image densities relative to ``base`` (in place)."""
    if not isinstance(spec, dict):
        return
    if spec.get("kind") == "image" and isinstance(spec.get("path"), str):
        p = Path(spec["path"])
        if not p.is_absolute():
            spec["path"] = str((base / p).resolve())
    for child in spec.get("factors", []) or spec.get("terms", []) or []:
        _resolve_paths(child, base)


def dump_scenario(s: Scenario) -> str:
    """The scenario as YAML, every field resolved.

    Parameters
    ----------
    s
        The scenario.

    Returns
    -------
    str
        YAML that :func:`load_scenario` reads back to an equal scenario.
    """
    # libyaml's emitter writes the same text as the Python one, 3x faster (100,000 positions)
    dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
    data = s.model_dump(mode="json")
    for o in data.get("obstacles") or []:
        if o.get("shape") == "circle":  # the default: the round shape of either dimension
            del o["shape"]
    return str(yaml.dump(data, Dumper=dumper, sort_keys=False))
