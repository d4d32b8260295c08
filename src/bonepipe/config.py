"""The workflow's configuration: defaults from the schema, per-bone-type settings, reference docs.

``config/schema.yaml`` is the one place every default lives. :func:`with_defaults`
deep-merges a user's configuration over them (so a bone type a user sets keeps
its built-in settings for the keys it does not name), the Snakefile validates
the result, and ``python -m bonepipe.config --markdown`` prints the README's
configuration reference from the schema's descriptions.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
from functools import cache
from pathlib import Path

import yaml

CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"
SCHEMA_PATH = CONFIG_DIR / "schema.yaml"
BONE_SHEET_SCHEMA_PATH = CONFIG_DIR / "bone_sheet.schema.yaml"
REFERENCE_MARKERS = ("<!-- config-reference:start -->", "<!-- config-reference:end -->")


@cache
def _read_yaml(path: str) -> dict:
    """A YAML file's content, read once per path (cached: callers copy before changing it)."""
    return yaml.safe_load(Path(path).read_text())


def load_schema(path: str | Path = SCHEMA_PATH) -> dict:
    """The configuration schema (a fresh copy).

    The file is read once per path and cached; every call returns a deep copy,
    which the caller may change.

    Parameters
    ----------
    path : str or pathlib.Path
        The schema file (default ``config/schema.yaml``).

    Returns
    -------
    dict
        The JSON schema (as YAML gives it).
    """
    return copy.deepcopy(_read_yaml(str(path)))


def bone_types() -> tuple[str, ...]:
    """The bone types bonepipe knows: the bone sheet schema's ``type`` enum.

    Returns
    -------
    tuple of str
        The types, in the order of ``config/bone_sheet.schema.yaml``.
    """
    return tuple(_read_yaml(str(BONE_SHEET_SCHEMA_PATH))["properties"]["type"]["enum"])


def check_bone_sheet(rows: list[dict], path: str | Path) -> None:
    """Check the bone sheet's rows against its schema, naming every bad bone.

    Parameters
    ----------
    rows : list of dict
        The sheet's rows, column name to text.
    path : str or Path
        The sheet (for the message).

    Raises
    ------
    ValueError
        One message listing, per bad row, the bone's name (or row number) and
        what is wrong: an unknown type or unit, a missing or extra column, a
        name that cannot be a path, a duplicate name.
    """
    import jsonschema

    validator = jsonschema.Draft202012Validator(load_schema(BONE_SHEET_SCHEMA_PATH))
    problems = []
    seen = set()
    for i, row in enumerate(rows):
        # the header is line 1 of the file
        who = row.get("name") or f"line {i + 2}"
        if not who.isprintable():  # a line break or tab in a name: quoted, so the message stays one line
            who = repr(who)
        for error in sorted(validator.iter_errors(row), key=lambda e: list(e.path)):
            column = ".".join(str(p) for p in error.path)
            problems.append(f"{who}: {column + ' ' if column else ''}{error.message}")
        if row.get("name") in seen:
            problems.append(f"{who}: duplicate name")
        seen.add(row.get("name"))
    if problems:
        raise ValueError(f"bone sheet {path}: " + "; ".join(problems))


def builtin_bone(name: str, path: str) -> str | None:
    """The built-in bone a bone sheet row takes, or None for a surface file.

    Parameters
    ----------
    name, path : str
        The row's ``name`` and ``path``: path ``builtin`` takes the built-in
        bone of its own name, ``builtin:T9`` the built-in T9.

    Returns
    -------
    str or None
    """
    if path == "builtin":
        return name
    return path.split(":", 1)[1] if path.startswith("builtin:") else None


def check_torso_scale(torso_scale: float | list[float], paths: list[str], sheet: str | Path) -> None:
    """Refuse a torso scale that would scale nothing: it applies to built-in bones only.

    Parameters
    ----------
    torso_scale : float or list of float
        The config's ``torso_scale`` (1 = unscaled; three factors for x, y, z).
    paths : list of str
        The ``path`` column of the bones being built.
    sheet : str or Path
        The bone sheet (for the message).

    Raises
    ------
    ValueError
        If the scale is not 1 and no bone is built-in (path ``builtin`` or ``builtin:NAME``):
        a file's surface is built at its own size.
    """
    factors = torso_scale if isinstance(torso_scale, list) else [torso_scale]
    builtin = any(builtin_bone("", p) is not None for p in paths)
    if any(f != 1 for f in factors) and not builtin:
        raise ValueError(
            f"config torso_scale {torso_scale}: scales the built-in procedural torso only, and bone sheet "
            f"{sheet} has no built-in bones to scale (use bone_sheet: config/torso.tsv)"
        )


def _resolve(node: dict, schema: dict) -> dict:
    """``node`` with a local ``$ref`` replaced by its target (its own keys win)."""
    if "$ref" not in node:
        return node
    target = schema
    for part in node["$ref"].lstrip("#/").split("/"):
        target = target[part]
    return {**target, **{k: v for k, v in node.items() if k != "$ref"}}


def _deep_merge(base: dict, over: dict) -> dict:
    """``over`` merged into a deep copy of ``base``: dicts merged key by key, anything else replaced."""
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def schema_defaults(schema: dict | None = None, node: dict | None = None) -> dict:
    """Every default of the schema, nested as the configuration is.

    Local ``$ref`` nodes are resolved. An object's own ``default`` takes
    precedence over the defaults of its properties, which fill the keys it
    does not set. An object property is included if it or anything below it
    has a default.

    Parameters
    ----------
    schema : dict, optional
        The schema (default: :func:`load_schema`).
    node : dict, optional
        The schema node to collect (default: the whole schema); used for the
        recursion.

    Returns
    -------
    dict
        The defaults (deep copies), keyed as the configuration.
    """
    schema = load_schema() if schema is None else schema
    node = _resolve(schema if node is None else node, schema)
    out = copy.deepcopy(node.get("default", {})) if node.get("type") == "object" else {}
    for key, sub in node.get("properties", {}).items():
        sub = _resolve(sub, schema)
        if sub.get("type") == "object":
            nested = _deep_merge(schema_defaults(schema, sub), out.get(key, {}))
            if nested or "default" in sub:
                out[key] = nested
        elif "default" in sub:
            out.setdefault(key, copy.deepcopy(sub["default"]))
    return out


def with_defaults(config: dict, schema: dict | None = None) -> dict:
    """A user's configuration deep-merged over the schema's defaults (a new dict).

    Parameters
    ----------
    config : dict
        The configuration as given (config files and ``--config`` merged).
    schema : dict, optional
        The schema (default: ``config/schema.yaml``).

    Returns
    -------
    dict
        The full configuration; validate it against the schema afterwards.
    """
    return _deep_merge(schema_defaults(schema), config or {})


COHORT_DIR = "cohort"


def phantom_configs(config: dict, schema: dict | None = None) -> dict[str, dict]:
    """The full configuration of every phantom of a cohort, checked.

    Each phantom's settings are deep-merged over the rest of ``config``; its
    files go under ``cohort/NAME`` (its ``tree``).

    Parameters
    ----------
    config : dict
        The full configuration (:func:`with_defaults`), with ``cohort``.
    schema : dict, optional
        The schema (default: ``config/schema.yaml``).

    Returns
    -------
    dict of str to dict
        NAME -> that phantom's configuration (``cohort`` empty, ``tree`` set),
        in the cohort's order.

    Raises
    ------
    ValueError
        Naming the phantom, for settings the schema refuses or a phantom that
        sets ``cohort`` or ``tree`` itself.
    """
    import jsonschema

    schema = load_schema() if schema is None else schema
    base = {k: v for k, v in config.items() if k not in ("cohort", "tree")}
    phantoms = {}
    for name, settings in (config.get("cohort") or {}).items():
        own = sorted({"cohort", "tree"} & set(settings))
        if own:
            raise ValueError(f"cohort {name}: a phantom cannot set {', '.join(own)}")
        merged = _deep_merge(base, settings) | {"cohort": {}, "tree": f"{COHORT_DIR}/{name}"}
        try:
            jsonschema.validate(merged, schema)
        except jsonschema.ValidationError as error:
            where = "/".join(str(p) for p in error.absolute_path) or "(top level)"
            raise ValueError(f"cohort {name}: {where}: {error.message}") from None
        phantoms[name] = merged
    return phantoms


def bone_type_settings(config: dict, bone_type: str) -> dict:
    """The structure settings of one bone type: ``bone_types.default`` with the type's own over it.

    The two are merged one level deep (a key the type sets replaces the
    default's value whole).

    Parameters
    ----------
    config : dict
        The full configuration (:func:`with_defaults`), with ``bone_types``.
    bone_type : str
        One of :func:`bone_types`.

    Returns
    -------
    dict
        The type's settings (a new dict; nested values are shared with
        ``config``).

    Raises
    ------
    ValueError
        For a type the bone sheet schema does not know.
    """
    if bone_type not in bone_types():
        raise ValueError(f"unknown bone type {bone_type!r} (use {', '.join(bone_types())})")
    types = config["bone_types"]
    return {**types.get("default", {}), **types.get(bone_type, {})}


def thin_settings(thin: dict, structure: dict) -> dict:
    """thin's settings for one bone type, named as :func:`~bonepipe.stages.thin.thin_trabecular`'s keywords.

    The names are also the thin CLI's options (underscores as dashes), so the
    cube pipeline and the benchmarks build thin as the rules do.

    Parameters
    ----------
    thin : dict
        Config ``thin`` (``mode``, ``sdf_rays``, ``sdf_cone_deg``,
        ``sdf_sample_mm``, ``spacing_mm``, ``max_passes``, ``tolerance``).
    structure : dict
        A bone type's settings (:func:`bone_type_settings`).

    Returns
    -------
    dict
        ``target_mm``, ``mode``, ``keep_fraction``, ``bv_tv_target_pct`` (either
        may be None: not set for the type), ``rays``, ``cone_deg``,
        ``sdf_sample_mm``, ``spacing_mm``, ``max_passes`` and ``tolerance``.
    """
    return {
        "target_mm": structure["thickness_target_mm"],
        "mode": thin["mode"],
        "keep_fraction": structure.get("keep_fraction"),
        "bv_tv_target_pct": structure.get("bv_tv_target_pct"),
        "rays": thin["sdf_rays"],
        "cone_deg": thin["sdf_cone_deg"],
        "sdf_sample_mm": thin["sdf_sample_mm"],
        "spacing_mm": thin["spacing_mm"],
        "max_passes": thin["max_passes"],
        "tolerance": thin["tolerance"],
    }


def fabric_axis(structure: dict) -> str:
    """The fabric axis that validate compares with a bone type's principal axis.

    A cone of wave directions about the principal axis makes plates across it:
    their normal, the shortest mean intercept length, lies along the axis (and
    the longest anywhere in the plates' plane). A girdle makes struts along it,
    as does no fabric at all by the same reading (an isotropic structure has no
    axis to follow; its angles are reported, not claimed).

    Parameters
    ----------
    structure : dict
        A bone type's settings (:func:`bone_type_settings`).

    Returns
    -------
    str
        ``"shortest"`` with a cone, else ``"longest"``
        (:func:`bonepipe.morphometry.mesh.fabric_of_cubes`' ``compared_axis``).
    """
    return "longest" if structure.get("cone_half_angle_deg") is None else "shortest"


def _rows(node: dict, schema: dict, prefix: str = "") -> list[tuple[str, str, str, str]]:
    rows = []
    for key, sub in node.get("properties", {}).items():
        shared = "$ref" in sub  # a bone type: its keys are those of bone_types.default
        sub = _resolve(sub, schema)
        name = f"{prefix}{key}"
        kind = sub.get("type", "")
        kind = " or ".join(kind) if isinstance(kind, list) else kind
        if "enum" in sub:
            kind = " \\| ".join(f"`{v}`" for v in sub["enum"])
        default = sub.get("default")
        shown = "" if kind == "object" or "default" not in sub else f"`{json.dumps(default)}`"
        if kind == "object" and default:
            shown = f"`{json.dumps(default)}`"
        rows.append((f"`{name}`", kind, shown, " ".join(str(sub.get("description", "")).split())))
        if kind == "object" and not shared:
            rows += _rows(sub, schema, name + ".")
    return rows


def config_reference_markdown(schema: dict | None = None) -> str:
    """The configuration reference as a Markdown table: key, type, default, description.

    Parameters
    ----------
    schema : dict, optional
        The schema (default: :func:`load_schema`).

    Returns
    -------
    str
        The table, one row per schema key (nested keys dotted), without a
        trailing newline.
    """
    schema = load_schema() if schema is None else schema
    lines = ["| key | type | default | description |", "|---|---|---|---|"]
    lines += [f"| {k} | {t} | {d} | {desc} |" for k, t, d, desc in _rows(schema, schema)]
    return "\n".join(lines)


def readme_with_reference(text: str, schema: dict | None = None) -> str:
    """``text`` (the README) with the generated reference between its two markers.

    Parameters
    ----------
    text : str
        The README's content, holding both :data:`REFERENCE_MARKERS`.
    schema : dict, optional
        The schema (default: :func:`load_schema`).

    Returns
    -------
    str
        ``text`` with whatever lay between the markers replaced by
        :func:`config_reference_markdown`.

    Raises
    ------
    ValueError
        If either marker is missing.
    """
    start, end = REFERENCE_MARKERS
    if start not in text or end not in text:
        raise ValueError(f"the README lacks the markers {start} and {end}")
    head, rest = text.split(start, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{start}\n{config_reference_markdown(schema)}\n{end}{tail}"


def main(argv: list[str] | None = None) -> int:
    """``python -m bonepipe.config --markdown`` prints the reference; ``--update README.md`` writes it in.

    ``--defaults`` prints every default as YAML.

    Parameters
    ----------
    argv : list of str, optional
        The command-line arguments, ``sys.argv[1:]`` by default.

    Returns
    -------
    int
        The exit status, 0.
    """
    p = argparse.ArgumentParser(prog="python -m bonepipe.config", description=__doc__.split("\n\n")[0])
    p.add_argument("--markdown", action="store_true", help="print the configuration reference")
    p.add_argument("--update", metavar="README", help="write the reference between the README's markers")
    p.add_argument("--defaults", action="store_true", help="print every default as YAML")
    a = p.parse_args(argv)
    if a.markdown:
        print(config_reference_markdown())
    if a.defaults:
        print(yaml.safe_dump(schema_defaults(), sort_keys=False))
    if a.update:
        path = Path(a.update)
        path.write_text(readme_with_reference(path.read_text()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
