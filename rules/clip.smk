rule clip:
    """Boolean intersection with the bone (manifold3d); largest component."""
    input:
        iso="results/{bone}/work/iso.ply",
        anchor="results/{bone}/work/anchor.ply",
        shape="results/{bone}/work/shape.json",
    output:
        mesh=temp("results/{bone}/work/clipped.ply"),
        info="results/{bone}/work/clip.json",
    log:
        "logs/{bone}/clip.log",
    benchmark:
        "benchmarks/{bone}/clip.tsv"
    priority: bone_priority
    conda:
        "../envs/bonepipe.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb("clip"),
        runtime=runtime_min("clip"),
    params:
        cli=BONEPIPE,
        band_min_faces=config["clip"]["band_min_faces"],
    shell:
        "{params.cli} clip --bone {wildcards.bone} --iso {input.iso} --anchor {input.anchor}"
        " --band-min-faces {params.band_min_faces} --out {output.mesh} --info {output.info} --log {log}"
