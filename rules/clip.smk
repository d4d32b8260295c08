rule clip:
    """Boolean intersection with the bone (manifold3d); largest component."""
    input:
        iso="results/{bone}/work/iso.ply",
        anchor="results/{bone}/work/anchor.ply",
        info="results/{bone}/work/prepare.json",
    output:
        mesh=temp("results/{bone}/work/clipped.ply"),
        info="results/{bone}/work/clip.json",
    log:
        "logs/{bone}/clip.log",
    benchmark:
        "benchmarks/{bone}/clip.tsv"
    params:
        cli=BONEPIPE,
    threads: 1
    resources:
        mem_mb=mem_mb("clip"),
    conda:
        "../envs/bonepipe.yaml"
    shell:
        "{params.cli} clip --bone {wildcards.bone} --iso {input.iso} --anchor {input.anchor}"
        " --out {output.mesh} --info {output.info} --log {log}"
