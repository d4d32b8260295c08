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
    # a cluster job with shape: each takes seconds, less than a job's own cost
    group:
        "setup"
    conda:
        "../envs/bonepipe.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb("prepare"),
        runtime=runtime_min("prepare"),
    params:
        cli=BONEPIPE,
        units=bone_units,
        thickness=config["cortical_thickness_mm"],
        extent=bone_param("extent_range_mm"),
    shell:
        "{params.cli} prepare --bone {wildcards.bone} --mesh {input} --units {params.units}"
        " --thickness-mm {params.thickness} --extent-range-mm {params.extent[0]} {params.extent[1]} --outer {output.outer} --inner {output.inner}"
        " --anchor {output.anchor} --info {output.info} --log {log}"
