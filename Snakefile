# bonepipe: trabecular bone models for virtual imaging trials.
# Stages per bone: torso (built-in bones) -> prepare -> shape -> field -> iso -> clip ->
# repair -> thin -> assemble -> voxelize -> validate; then aggregate and report.
# A config with a `cohort` builds each of its phantoms by this same workflow under cohort/NAME/.
import os
import sys

from snakemake.utils import min_version, validate

min_version("8.0")


configfile: os.path.join(workflow.basedir, "config", "config.yaml")


# the package is run from the source tree, so the same rules work in a venv and in the conda env
SRC = os.path.join(workflow.basedir, "src")
if SRC not in sys.path:
    sys.path.insert(0, SRC)
from bonepipe.config import with_defaults  # noqa: E402 (after the path is set)

config.update(with_defaults(config))
validate(config, schema="config/schema.yaml")


if config["cohort"]:

    include: "rules/cohort.smk"

    rule all:
        default_target: True
        input:
            cohort_outputs(),

else:

    include: "rules/common.smk"
    include: "rules/torso.smk"
    include: "rules/prepare.smk"
    include: "rules/shape.smk"
    include: "rules/field.smk"
    include: "rules/iso.smk"
    include: "rules/clip.smk"
    include: "rules/repair.smk"
    include: "rules/thin.smk"
    include: "rules/tune.smk"
    include: "rules/assemble.smk"
    include: "rules/voxelize.smk"
    include: "rules/validate.smk"
    include: "rules/report.smk"
    include: "rules/calibrate.smk"
    include: "rules/ct.smk"

    report: "report/workflow.rst"

    rule all:
        # a cohort's phantom (a module, its tree set) leaves the default target to the cohort's own
        default_target: not config["tree"]
        input:
            all_outputs(),
