rule validate:
    """Morphometry of one bone from its meshes (and label volumes) -> metrics.json."""
    input:
        inner="results/{bone}/inner.ply",
        trabecular="results/{bone}/trabecular.ply",
        marrow="results/{bone}/marrow.ply",
        voxel_info="results/{bone}/work/voxelize.json",
        assemble_info="results/{bone}/work/assemble.json",
        labels="results/{bone}/labels.nii.gz",
        shape="results/{bone}/work/shape.json",
        waves="results/{bone}/work/waves.npz",
    output:
        "results/{bone}/metrics.json",
    log:
        "logs/{bone}/validate.log",
    benchmark:
        "benchmarks/{bone}/validate.tsv"
    priority: bone_priority
    conda:
        "../envs/bonepipe.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb("validate"),
        runtime=runtime_min("validate"),
    params:
        cli=BONEPIPE,
        bone_type=lambda wildcards: BONES.loc[wildcards.bone, "type"],
        rays=config["validate"]["sdf_rays"],
        sdf_sample=config["validate"]["sdf_sample_mm"],
        n_sub=config["validate"]["n_subvolumes"],
        sub_mm=config["validate"]["subvolume_mm"],
        sub_voxel=config["validate"]["subvolume_voxel_mm"],
        sample=config["validate"]["sample_mm"],
        margin=config["tune"]["margin_mm"],
        check=check_voxel_mm,
        check_mm=config["validate"]["check_cube_mm"],
        n_conn=config["validate"]["n_connectivity_cubes"],
        n_fabric=config["validate"]["n_fabric_cubes"],
        fabric_mm=config["validate"]["fabric_cube_mm"],
        fabric_voxel=config["validate"]["fabric_voxel_mm"],
        fabric_axis=bone_fabric_axis,
        seed=config["seed"],
    shell:
        "{params.cli} validate --bone {wildcards.bone} --bone-type {params.bone_type}"
        " --inner {input.inner} --trabecular {input.trabecular} --marrow {input.marrow}"
        " --voxel-info {input.voxel_info} --assemble-info {input.assemble_info} --labels {input.labels} --waves {input.waves}"
        " --sdf-rays {params.rays} --sdf-sample-mm {params.sdf_sample}"
        " --n-subvolumes {params.n_sub} --subvolume-mm {params.sub_mm} --subvolume-voxel-mm {params.sub_voxel}"
        " --sample-mm {params.sample} --margin-mm {params.margin}"
        " --check-voxel-mm {params.check} --check-cube-mm {params.check_mm}"
        " --n-connectivity-cubes {params.n_conn}"
        " --n-fabric-cubes {params.n_fabric} --fabric-cube-mm {params.fabric_mm} --fabric-voxel-mm {params.fabric_voxel}"
        " --fabric-axis {params.fabric_axis}"
        " --seed {params.seed} --out {output} --log {log}"


rule aggregate:
    """One row per bone: results/morphometry.csv."""
    input:
        expand("results/{bone}/metrics.json", bone=BONES.index),
    output:
        report("results/morphometry.csv", caption="../report/morphometry.rst", category="Validation"),
    log:
        "logs/aggregate.log",
    benchmark:
        "benchmarks/aggregate.tsv"
    conda:
        "../envs/bonepipe.yaml"
    threads: 1
    resources:
        mem_mb=job_mem_mb(500),
    params:
        cli=BONEPIPE,
    shell:
        "{params.cli} aggregate --bone all --out {output} {input} --log {log}"


rule validation:
    """Per bone type: model means beside the empirical ranges (Tables 2-6)."""
    input:
        morphometry="results/morphometry.csv",
        targets=target_files(),
    output:
        csv=report("results/validation.csv", caption="../report/validation.rst", category="Validation"),
        md="results/validation.md",
    log:
        "logs/validation.log",
    benchmark:
        "benchmarks/validation.tsv"
    conda:
        "../envs/bonepipe.yaml"
    threads: 1
    resources:
        mem_mb=job_mem_mb(500),
    params:
        cli=BONEPIPE,
    shell:
        "{params.cli} validation --bone all --morphometry {input.morphometry} --targets {input.targets}"
        " --csv {output.csv} --md {output.md} --log {log}"


rule benchmarks:
    """Gather every rule's benchmark file and logged peak memory: results/benchmarks.csv."""
    input:
        expand("results/{bone}/metrics.json", bone=BONES.index),
    output:
        report("results/benchmarks.csv", caption="../report/benchmarks_table.rst", category="Benchmarks"),
    log:
        "logs/benchmarks.log",
    benchmark:
        "benchmarks/benchmarks.tsv"
    conda:
        "../envs/bonepipe.yaml"
    threads: 1
    resources:
        mem_mb=job_mem_mb(500),
    params:
        cli=BONEPIPE,
        field_spacing=1.0 / config["field"]["samples_per_mm"],
        thin_spacing=config["thin"]["spacing_mm"],
        voxel=config["voxel_size_mm"],
        clip_band=config["clip"]["band_min_faces"],
        assemble_band=config["assemble"]["band_min_faces"],
    shell:
        "{params.cli} benchmarks --bone all --out {output} --dir benchmarks --results results --logs logs"
        " --field-spacing-mm {params.field_spacing} --thin-spacing-mm {params.thin_spacing}"
        " --voxel-size-mm {params.voxel} --clip-band-min-faces {params.clip_band}"
        " --assemble-band-min-faces {params.assemble_band} --log {log}"
