# bonepipe: trabecular bone models for virtual imaging trials.
# Stages per bone: torso (built-in bones) -> prepare -> field -> iso -> clip ->
# repair -> thin -> assemble -> voxelize -> validate; then aggregate.
import os

from snakemake.utils import min_version, validate

min_version("8.0")


configfile: os.path.join(workflow.basedir, "config", "config.yaml")


validate(config, schema="config/schema.yaml")


include: "rules/common.smk"
include: "rules/torso.smk"
include: "rules/prepare.smk"
include: "rules/field.smk"
include: "rules/iso.smk"
include: "rules/clip.smk"
include: "rules/repair.smk"
include: "rules/thin.smk"
include: "rules/assemble.smk"
include: "rules/voxelize.smk"
include: "rules/validate.smk"
include: "rules/report.smk"


report: "report/workflow.rst"


rule all:
    input:
        all_outputs(),
    default_target: True
