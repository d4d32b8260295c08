rule shape:
    """The bone's size and shape as the memory model reads them (every later rule's mem_mb)."""
    input:
        outer="results/{bone}/outer.ply",
        inner="results/{bone}/inner.ply",
    output:
        "results/{bone}/work/shape.json",
    log:
        "logs/{bone}/shape.log",
    benchmark:
        "benchmarks/{bone}/shape.tsv"
    group:
        "setup"
    conda:
        "../envs/bonepipe.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb("shape"),
        runtime=runtime_min("shape"),
    params:
        cli=BONEPIPE,
    shell:
        "{params.cli} shape --bone {wildcards.bone} --outer {input.outer} --inner {input.inner}"
        " --out {output} --log {log}"
