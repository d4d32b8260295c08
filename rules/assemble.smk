rule assemble:
    """Eq. (3): cortical shell union trabecular network; marrow is the rest."""
    input:
        outer="results/{bone}/outer.ply",
        inner="results/{bone}/inner.ply",
        thinned="results/{bone}/work/tuned.ply",
        shape="results/{bone}/work/shape.json",
    output:
        cortical="results/{bone}/cortical.ply",
        trabecular="results/{bone}/trabecular.ply",
        marrow="results/{bone}/marrow.ply",
        bone="results/{bone}/bone.ply",
        info="results/{bone}/work/assemble.json",
    log:
        "logs/{bone}/assemble.log",
    benchmark:
        "benchmarks/{bone}/assemble.tsv"
    priority: bone_priority
    conda:
        "../envs/bonepipe.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb("assemble"),
        runtime=runtime_min("assemble"),
    params:
        cli=BONEPIPE,
        band_min_faces=config["assemble"]["band_min_faces"],
    shell:
        "{params.cli} assemble --bone {wildcards.bone} --outer {input.outer} --inner {input.inner}"
        " --thinned {input.thinned} --cortical {output.cortical} --trabecular {output.trabecular}"
        " --marrow {output.marrow} --bone-out {output.bone} --info {output.info}"
        " --band-min-faces {params.band_min_faces} --log {log}"
