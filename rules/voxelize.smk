rule voxelize:
    """Labels 0 outside, 1 cortical, 2 trabecular, 3 marrow as NIfTI (mm affine)."""
    input:
        outer="results/{bone}/outer.ply",
        inner="results/{bone}/inner.ply",
        trabecular="results/{bone}/trabecular.ply",
        shape="results/{bone}/work/shape.json",
    output:
        labels="results/{bone}/labels.nii.gz",
        info="results/{bone}/work/voxelize.json",
    log:
        "logs/{bone}/voxelize.log",
    benchmark:
        "benchmarks/{bone}/voxelize.tsv"
    priority: bone_priority
    conda:
        "../envs/bonepipe.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb("voxelize"),
        runtime=runtime_min("voxelize"),
    params:
        cli=BONEPIPE,
        voxel=config["voxel_size_mm"],
        axes=lambda wildcards: bone_axes(wildcards.bone),
    shell:
        "{params.cli} voxelize --bone {wildcards.bone} --outer {input.outer} --inner {input.inner}"
        " --trabecular {input.trabecular} --out {output.labels} --info {output.info}"
        " --voxel-size-mm {params.voxel} --axes {params.axes} --log {log}"
