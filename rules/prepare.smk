rule prepare:
    """Load the bone in mm, orient it outward, offset the inner cortical surface."""
    input:
        bone_source,
    output:
        outer="results/{bone}/outer.ply",
        inner="results/{bone}/inner.ply",
        anchor="results/{bone}/work/anchor.ply",
        info="results/{bone}/work/prepare.json",
    log:
        "logs/{bone}/prepare.log",
    benchmark:
        "benchmarks/{bone}/prepare.tsv"
    conda:
        "../envs/bonepipe.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb("prepare"),
    params:
        cli=BONEPIPE,
        units=bone_units,
        thickness=config["cortical_thickness_mm"],
    shell:
        "{params.cli} prepare --bone {wildcards.bone} --mesh {input} --units {params.units}"
        " --thickness-mm {params.thickness} --outer {output.outer} --inner {output.inner}"
        " --anchor {output.anchor} --info {output.info} --log {log}"
