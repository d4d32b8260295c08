"""The configuration: every default in the schema, strict validation, docs generated from it."""

import re
from pathlib import Path

import jsonschema
import pytest
import yaml
from conftest import snakemake

from bonepipe import config as C

ROOT = Path(__file__).resolve().parents[1]


def validate(cfg):
    jsonschema.Draft202012Validator(C.load_schema()).validate(cfg)


def full_config(**over):
    return C.with_defaults(C._deep_merge(yaml.safe_load((ROOT / "config" / "config.yaml").read_text()), over))


def objects(node, schema, path="config"):
    """Every node of the schema with its dotted path (a bone type's keys under $defs)."""
    yield path, node
    for key, sub in node.get("properties", {}).items():
        yield from objects(sub, schema, f"{path}.{key}")
    for key, sub in node.get("$defs", {}).items():
        yield from objects(sub, schema, f"$defs.{key}")


def test_the_default_config_is_the_schema_defaults_and_validates():
    cfg = full_config()
    validate(cfg)
    assert cfg["bone_types"]["sternum"] == {
        "wavelength_mm": 0.57,
        "spectral_width": 0.05,
        "cone_half_angle_deg": 45,
        "volume_fraction": 0.7,
        "keep_fraction": 0.27,
    }
    # every type's field stays above the field grid's shortest wavelength, 2 h (1 + 3 w)
    for t in C.bone_types():
        st = C.bone_type_settings(cfg, t)
        assert st["wavelength_mm"] > 2 / cfg["field"]["samples_per_mm"] * (1 + 3 * st["spectral_width"]), t
    assert cfg["field"]["samples_per_mm"] == 5 and cfg["voxel_size_mm"] == 0.1
    assert cfg["thin"]["mode"] == "proportional"


def test_every_key_is_described_and_every_object_is_closed():
    schema = C.load_schema()
    for path, node in objects(schema, schema):
        if C._resolve(node, schema).get("type") == "object" and path != "config.cohort":
            # (a cohort's keys are phantom names; each phantom's settings are checked whole: phantom_configs)
            assert C._resolve(node, schema).get("additionalProperties") is False, path
        if path not in ("config", "$defs.bone_type"):
            assert node.get("description"), f"{path} has no description"
    sheet = C.load_schema(C.BONE_SHEET_SCHEMA_PATH)
    assert sheet["additionalProperties"] is False
    assert all(p.get("description") for p in sheet["properties"].values())


def test_validate_compares_the_plates_normal_with_a_cone_and_the_struts_with_a_girdle():
    cfg = full_config()
    axes = {t: C.fabric_axis(C.bone_type_settings(cfg, t)) for t in C.bone_types()}
    # the sternum's cone makes plates across z; the girdles struts along the axis; the scapula has none
    assert axes == {t: "shortest" if t == "sternum" else "longest" for t in C.bone_types()}
    rib = C.bone_type_settings(
        full_config(bone_types={"rib": {"cone_half_angle_deg": 30, "girdle_half_angle_deg": None}}), "rib"
    )
    assert C.fabric_axis(rib) == "shortest"


def test_a_user_type_setting_is_merged_over_the_built_in_one():
    cfg = full_config(bone_types={"sternum": {"keep_fraction": 0.25}, "default": {"thickness_target_mm": 0.2}})
    sternum = C.bone_type_settings(cfg, "sternum")
    assert sternum["keep_fraction"] == 0.25 and sternum["wavelength_mm"] == 0.57
    # a key the type sets itself keeps its value; one it does not comes from the user's default
    assert sternum["volume_fraction"] == 0.7 and sternum["thickness_target_mm"] == 0.2
    rib = C.bone_type_settings(cfg, "rib")
    assert rib["wavelength_mm"] == 0.62 and rib["keep_fraction"] == 0.40 and rib["thickness_target_mm"] == 0.2
    assert rib["frame"] == "centreline" and C.bone_type_settings(cfg, "sternum")["frame"] == "world"
    with pytest.raises(ValueError, match="unknown bone type 'femur'"):
        C.bone_type_settings(cfg, "femur")


@pytest.mark.parametrize(
    "over, message",
    [
        ({"fields": {}}, "Additional properties"),
        ({"thin": {"sdf_ray": 30}}, "Additional properties"),
        ({"bone_types": {"femur": {}}}, "Additional properties"),
        ({"seed": "one"}, "is not of type 'integer'"),
        ({"bone_types": {"rib": {"volume_fraction": 1.2}}}, "greater than or equal to the maximum"),
        ({"bone_types": {"default": {"volume_fraction": 0.0}}}, "less than or equal to the minimum"),
        ({"voxel_size_mm": 0}, "less than or equal to the minimum"),
        ({"field": {"samples_per_mm": -5}}, "less than or equal to the minimum"),
        ({"thin": {"mode": "halve"}}, "is not one of"),
    ],
)
def test_a_bad_config_is_refused(over, message):
    with pytest.raises(jsonschema.ValidationError, match=re.escape(message)):
        validate(full_config(**over))


def test_a_cohort_gives_each_phantom_the_config_with_its_own_settings_over_it():
    cfg = full_config(
        torso_scale=0.5,
        include=["T1"],
        cohort={"small": {}, "tall": {"torso_scale": [1.0, 1.0, 1.2], "seed": 7, "thin": {"max_passes": 2}}},
    )
    validate(cfg)
    phantoms = C.phantom_configs(cfg)
    assert list(phantoms) == ["small", "tall"]
    small, tall = phantoms["small"], phantoms["tall"]
    assert small["tree"] == "cohort/small" and tall["tree"] == "cohort/tall"
    assert small["cohort"] == {} and tall["cohort"] == {}
    assert small == cfg | {"cohort": {}, "tree": "cohort/small"}  # no settings of its own: the config itself
    assert tall["torso_scale"] == [1.0, 1.0, 1.2] and tall["seed"] == 7 and tall["include"] == ["T1"]
    assert tall["thin"]["max_passes"] == 2 and tall["thin"]["mode"] == cfg["thin"]["mode"]  # deep-merged


@pytest.mark.parametrize(
    "phantom, message",
    [
        ({"torso_scale": [1.0, 1.0]}, "cohort tall: torso_scale:"),
        ({"seed": "one"}, "cohort tall: seed: 'one' is not of type 'integer'"),
        ({"thin": {"sdf_ray": 3}}, "cohort tall: thin: Additional properties"),
        ({"cohort": {"x": {}}}, "cohort tall: a phantom cannot set cohort"),
        ({"tree": "elsewhere"}, "cohort tall: a phantom cannot set tree"),
    ],
)
def test_a_bad_phantom_is_refused_naming_it(phantom, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        C.phantom_configs(full_config(cohort={"small": {}, "tall": phantom}))


def test_a_cohort_phantom_name_must_be_an_identifier():
    with pytest.raises(jsonschema.ValidationError, match="does not match"):
        validate(full_config(cohort={"2 tall": {}}))


def test_the_bone_types_are_the_bone_sheet_schemas():
    assert C.bone_types() == ("vertebra", "rib", "sternum", "clavicle", "scapula")
    assert set(C.bone_types()) == set(C.load_schema()["properties"]["bone_types"]["properties"]) - {"default"}
    from bonepipe.phantom import BONE_TYPES

    assert set(BONE_TYPES.values()) == set(C.bone_types())


def test_the_readme_configuration_reference_is_generated_from_the_schema():
    readme = (ROOT / "README.md").read_text()
    assert C.readme_with_reference(readme) == readme, "run: python -m bonepipe.config --update README.md"
    reference = C.config_reference_markdown()
    schema = C.load_schema()
    for path, _ in objects(schema, schema):
        if path != "config" and not path.startswith("$defs") and path.count(".") <= 3:
            key = path.removeprefix("config.")
            if not re.match(r"bone_types\.(vertebra|rib|sternum|clavicle|scapula)\.", key):
                assert f"`{key}`" in reference, path


def test_the_cli_requires_every_parameter_a_rule_passes():
    from bonepipe.cli import build_parser

    optional = {"--bone", "--log", "--help", "--cone-deg", "--girdle-deg", "--centreline", "--keep-fraction"}
    optional |= {"--conn-d-target-mm3", "--full-box", "--bv-tv-target-pct"}
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "stage")
    for stage, p in sub.choices.items():
        for action in p._actions:
            flags = set(action.option_strings)
            if not flags or flags & optional:
                continue
            assert action.required, f"bonepipe {stage} {sorted(flags)} has a default"
    # the field's optional fabric and frame are real choices (isotropic, world frame when omitted),
    # not hidden defaults
    field = sub.choices["field"]
    for flag in ("--cone-deg", "--girdle-deg", "--centreline"):
        assert next(a for a in field._actions if flag in a.option_strings).default is None


def test_the_conda_env_pins_what_pyproject_does():
    import tomllib

    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    env = yaml.safe_load((ROOT / "envs" / "bonepipe.yaml").read_text())["dependencies"]
    pip = next(d["pip"] for d in env if isinstance(d, dict))
    conda = [d for d in env if isinstance(d, str)]
    listed = {
        re.split(r"[ <>=]", d.replace("-base", ""), maxsplit=1)[0].strip(): d.replace(" ", "") for d in conda + pip
    }
    for dep in deps:
        name = re.split(r"[<>=\[]", dep, maxsplit=1)[0].strip()
        if name == "snakemake":  # the workflow engine runs the rules; their env needs no copy
            continue
        assert name in listed, f"{name} missing from envs/bonepipe.yaml"
        bound = dep.split("#")[0].replace(" ", "")[len(name) :]
        assert listed[name].endswith(bound), (dep, listed[name])


@pytest.mark.workflow
def test_snakemake_refuses_a_bad_config_before_any_job(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("thin:\n  sdf_ray: 30\n")
    res = snakemake(tmp_path, "-n", "--configfile", bad)
    assert res.returncode != 0
    assert "sdf_ray" in res.stdout + res.stderr
    assert not (tmp_path / "results").exists()


def test_a_bad_bone_sheet_is_refused_naming_each_bone():
    good = {"name": "L3", "type": "vertebra", "path": "/data/L3.obj", "units": "m"}
    C.check_bone_sheet([good], "bones.tsv")
    rows = [
        good,
        {**good, "name": "femur", "type": "longbone"},
        {**good, "name": "T1", "units": "inch"},
        {**good, "name": "L3"},
        {**good, "name": "a/b"},
        {"name": "rib_x", "type": "rib", "path": "x.stl"},
        {**good, "name": "T2", "axes": "LAX"},
    ]
    with pytest.raises(ValueError) as err:
        C.check_bone_sheet(rows, "bones.tsv")
    msg = str(err.value)
    assert msg.startswith("bone sheet bones.tsv: ") and "\n" not in msg
    for part in (
        "femur: type 'longbone' is not one of",
        "T1: units 'inch' is not one of",
        "L3: duplicate name",
        "a/b: name 'a/b' does not match",
        "rib_x: 'units' is a required property",
        "T2: axes 'LAX' does not match",
    ):
        assert part in msg, part


@pytest.mark.parametrize("preset", ["healthy", "osteopenic", "osteoporotic"])
def test_each_preset_aims_inside_its_own_ranges(preset):
    import yaml

    from bonepipe.morphometry.targets import load_targets

    over = yaml.safe_load((ROOT / "config" / "presets" / f"{preset}.yaml").read_text())
    cfg = full_config(**over)
    targets = load_targets([ROOT / cfg["targets"], *(ROOT / p for p in cfg["targets_overrides"])])
    vertebra = C.bone_type_settings(cfg, "vertebra")
    low, high = targets["vertebra"]["BV/TV"]["range"]
    if preset == "healthy":
        assert vertebra["bv_tv_target_pct"] is None and targets == load_targets([ROOT / "config" / "targets.yaml"])
    else:
        assert low <= vertebra["bv_tv_target_pct"] <= high
        # the override replaces the vertebra's ranges it names, and nothing else
        assert targets["rib"] == load_targets([ROOT / "config" / "targets.yaml"])["rib"]
        assert "DA" in targets["vertebra"]


def test_a_sheet_row_names_its_built_in_bone():
    assert C.builtin_bone("T9", "builtin") == "T9"
    assert C.builtin_bone("my_T9", "builtin:T9") == "T9"
    assert C.builtin_bone("T9", "bones/T9.stl") is None


def test_a_torso_scale_needs_a_built_in_bone_to_scale():
    C.check_torso_scale(1.0, ["bone.stl"], "bones.tsv")
    C.check_torso_scale([1, 1, 1], ["bone.stl"], "bones.tsv")
    C.check_torso_scale(0.5, ["builtin", "bone.stl"], "bones.tsv")
    C.check_torso_scale([1.0, 1.0, 1.2], ["builtin:T9"], "bones.tsv")
    with pytest.raises(ValueError, match=r"torso_scale \[1, 1, 1.2\]: .* bone sheet bones.tsv has no built-in bones"):
        C.check_torso_scale([1, 1, 1.2], ["bone.stl"], "bones.tsv")


def test_a_bone_name_with_a_line_break_is_quoted_in_a_one_line_error():
    # found by tests/test_fuzz.py: the name was written as it is, breaking the message's line
    row = {"name": "T6\nT7", "type": "vertebra", "path": "t6.stl", "units": "mm"}
    with pytest.raises(ValueError) as error:
        C.check_bone_sheet([row], "bones.tsv")
    assert "\n" not in str(error.value) and "'T6\\nT7'" in str(error.value)
