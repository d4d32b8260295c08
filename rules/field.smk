rule field:
    """Eq. (1) on the 5 samples/mm grid over the inner surface's box (bone blocks only)."""
    input:
        unpack(centreline_input),
        inner="results/{bone}/inner.ply",
        shape="results/{bone}/work/shape.json",
    output:
        field=temp("results/{bone}/work/field.npz"),
        waves="results/{bone}/work/waves.npz",
    log:
        "logs/{bone}/field.log",
    benchmark:
        "benchmarks/{bone}/field.tsv"
    priority: bone_priority
    # a cluster job with iso: each takes seconds, less than a job's own cost
    group:
        "surface"
    conda:
        "../envs/bonepipe.yaml"
    # one thread: the field takes seconds, and a 2-thread job on a 2-core machine waits until
    # no other bone's job runs (measured: the sternum's 10 s field waited an hour); the NUFFT
    # uses more where a cluster profile or --set-threads field=N gives them
    threads: 1
    resources:
        mem_mb=mem_mb("field"),
        runtime=runtime_min("field"),
        # resources, not params: a new budget never reruns a bone
        largest_job_mb=largest_job_mb,
        mem_budget_mb=mem_budget_mb,
    params:
        cli=BONEPIPE,
        seed=config["seed"],
        n_waves=config["field"]["n_waves"],
        samples=config["field"]["samples_per_mm"],
        buffer=config["field"]["buffer_mm"],
        full_box="" if config["field"]["restrict_to_bone"] else "--full-box",
        wavelength=bone_param("wavelength_mm"),
        width=bone_param("spectral_width"),
        cone=optional_flag("--cone-deg", "cone_half_angle_deg"),
        girdle=optional_flag("--girdle-deg", "girdle_half_angle_deg"),
        centreline=centreline_flag,
        fraction=bone_param("volume_fraction"),
    shell:
        "{params.cli} field --bone {wildcards.bone} --inner {input.inner} --out {output.field}"
        " --waves {output.waves} --seed {params.seed} --n-waves {params.n_waves}"
        " --wavelength-mm {params.wavelength} --spectral-width {params.width} {params.cone} {params.girdle}"
        " --samples-per-mm {params.samples} --buffer-mm {params.buffer} {params.full_box}"
        " --volume-fraction {params.fraction} {params.centreline} --threads {threads}"
        " --largest-job-mb {resources.largest_job_mb} --mem-budget-mb {resources.mem_budget_mb} --log {log}"


rule centreline:
    """The centreline of a long curved bone (its field's frame), from its outer surface."""
    input:
        outer="results/{bone}/outer.ply",
    output:
        centreline="results/{bone}/centreline.csv",
        info="results/{bone}/work/centreline.json",
    log:
        "logs/{bone}/centreline.log",
    benchmark:
        "benchmarks/{bone}/centreline.tsv"
    priority: bone_priority
    conda:
        "../envs/bonepipe.yaml"
    threads: 1
    resources:
        mem_mb=job_mem_mb(1000),
    params:
        cli=BONEPIPE,
        # the field is drawn up to its buffer beyond the inner surface, on grid points: one step more
        margin=config["field"]["buffer_mm"] + 1.0 / config["field"]["samples_per_mm"],
    shell:
        "{params.cli} centreline --bone {wildcards.bone} --outer {input.outer} --out {output.centreline}"
        " --margin-mm {params.margin} --info {output.info} --log {log}"
