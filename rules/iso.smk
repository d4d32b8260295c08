rule iso:
    """Closed iso-surface G = xi (Eq. 2)."""
    input:
        field="results/{bone}/work/field.npz",
        shape="results/{bone}/work/shape.json",
    output:
        temp("results/{bone}/work/iso.ply"),
    log:
        "logs/{bone}/iso.log",
    benchmark:
        "benchmarks/{bone}/iso.tsv"
    priority: bone_priority
    group:
        "surface"
    conda:
        "../envs/bonepipe.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb("iso"),
        runtime=runtime_min("iso"),
    params:
        cli=BONEPIPE,
    shell:
        "{params.cli} iso --bone {wildcards.bone} --field {input.field} --out {output} --log {log}"
