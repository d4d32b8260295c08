rule repair:
    """PyMeshLab checks and repairs: 2-manifold, watertight, no self-intersections."""
    input:
        mesh="results/{bone}/work/clipped.ply",
        shape="results/{bone}/work/shape.json",
    output:
        mesh=temp("results/{bone}/work/repaired.ply"),
        info="results/{bone}/work/repair.json",
    log:
        "logs/{bone}/repair.log",
    benchmark:
        "benchmarks/{bone}/repair.tsv"
    priority: bone_priority
    conda:
        "../envs/bonepipe.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb("repair"),
        runtime=runtime_min("repair"),
    params:
        cli=BONEPIPE,
    shell:
        "{params.cli} repair --bone {wildcards.bone} --mesh {input.mesh} --out {output.mesh}"
        " --info {output.info} --log {log}"
