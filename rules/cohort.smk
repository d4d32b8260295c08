# A cohort: each phantom is this workflow again, as a Snakemake module with its own config and its
# files under cohort/NAME/ (bonepipe.config.phantom_configs), so one DAG (one submission) holds them all.
# The loop calls what `module NAME:` and `use rule * from NAME as NAME_*` compile to: names from the config.
from bonepipe.config import phantom_configs

PHANTOMS = phantom_configs(config)


for _name, _config in PHANTOMS.items():
    workflow.module(
        name=_name,
        snakefile=os.path.join(workflow.basedir, "Snakefile"),
        config=_config,
        prefix=_config["tree"],
    )
    workflow.userule(rules=["*"], from_module=_name, exclude_rules=[], name_modifier=f"{_name}_*", lineno=1)(
        lambda: None
    )


def cohort_outputs():
    """Every phantom's outputs (each module's own `all`)."""
    return [f for name in PHANTOMS for f in getattr(rules, f"{name}_all").input]
