rule tune:
    """Connectivity tuning: the thinnest necks cut until Conn.D is the type's target (none: a hard link)."""
    input:
        mesh="results/{bone}/work/thinned.ply",
        anchor="results/{bone}/work/anchor.ply",
        shape="results/{bone}/work/shape.json",
    output:
        mesh=temp("results/{bone}/work/tuned.ply"),
        info="results/{bone}/work/tune.json",
    log:
        "logs/{bone}/tune.log",
    benchmark:
        "benchmarks/{bone}/tune.tsv"
    priority: bone_priority
    conda:
        "../envs/bonepipe.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb("tune"),
        runtime=runtime_min("tune"),
        # a resource, not a param: the results do not depend on it, so a change reruns nothing
        most_threads=most_threads,
    params:
        cli=BONEPIPE,
        target=optional_flag("--conn-d-target-mm3", "conn_d_target_mm3"),
        tolerance=config["tune"]["tolerance"],
        rounds=config["tune"]["max_rounds"],
        ratio=config["tune"]["cut_radius_ratio"],
        rays=config["thin"]["sdf_rays"],
        cone=config["thin"]["sdf_cone_deg"],
        sample=config["thin"]["sdf_sample_mm"],
        margin=config["tune"]["margin_mm"],
    shell:
        "{params.cli} tune --bone {wildcards.bone} --mesh {input.mesh} --anchor {input.anchor}"
        " --out {output.mesh} --info {output.info} {params.target} --tolerance {params.tolerance}"
        " --max-rounds {params.rounds} --cut-radius-ratio {params.ratio} --rays {params.rays}"
        " --cone-deg {params.cone} --sdf-sample-mm {params.sample} --margin-mm {params.margin}"
        " --threads {threads} --most-threads {resources.most_threads} --log {log}"
