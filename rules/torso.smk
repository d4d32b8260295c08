wildcard_constraints:
    builtin="|".join(BONE_NAMES),


rule torso:
    """Write one built-in torso bone (outer cortical surface, mm, torso frame)."""
    output:
        "resources/bones/{builtin}.stl",
    log:
        "logs/{builtin}/torso.log",
    benchmark:
        "benchmarks/{builtin}/torso.tsv"
    conda:
        "../envs/bonepipe.yaml"
    threads: 1
    resources:
        mem_mb=job_mem_mb(1000),
    params:
        cli=BONEPIPE,
        scale=torso_scale_text(),
    shell:
        "{params.cli} torso --bone {wildcards.builtin} --scale {params.scale} --out {output} --log {log}"
