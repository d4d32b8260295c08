rule render:
    """Per bone: cortical cut-away (like Fig. 4) and a thickness-coloured close-up (like Fig. 2)."""
    input:
        cortical="results/{bone}/cortical.ply",
        trabecular="results/{bone}/trabecular.ply",
        marrow="results/{bone}/marrow.ply",
    output:
        cutaway=report(
            "results/{bone}/cutaway.png",
            caption="../report/cutaway.rst",
            category="Bones",
            subcategory="{bone}",
            labels={"bone": "{bone}", "figure": "cut-away"},
        ),
        thickness=report(
            "results/{bone}/thickness.png",
            caption="../report/thickness.rst",
            category="Bones",
            subcategory="{bone}",
            labels={"bone": "{bone}", "figure": "thickness close-up"},
        ),
        preview="results/{bone}/trabecular_preview.ply",
    log:
        "logs/{bone}/render.log",
    benchmark:
        "benchmarks/{bone}/render.tsv"
    priority: bone_priority
    conda:
        "../envs/bonepipe.yaml"
    threads: 1
    resources:
        # the whole trabecular surface and its cut-away part, then the marrow's
        mem_mb=mem_mb("render"),
        runtime=runtime_min("render"),
    params:
        cli=BONEPIPE,
        closeup=config["report"]["closeup_mm"],
        preview_faces=config["report"]["preview_faces"],
        axes=lambda wildcards: bone_axes(wildcards.bone),
    shell:
        "{params.cli} render --bone {wildcards.bone} --cortical {input.cortical} --trabecular {input.trabecular}"
        " --marrow {input.marrow} --cutaway {output.cutaway} --thickness {output.thickness}"
        " --preview {output.preview} --closeup-mm {params.closeup} --preview-faces {params.preview_faces}"
        " --axes {params.axes} --log {log}"


rule figures:
    """Whole torso (like Fig. 5), Tb.Th / Tb.Sp histograms, benchmark plot."""
    input:
        metrics=expand("results/{bone}/metrics.json", bone=BONES.index),
        previews=expand("results/{bone}/trabecular_preview.ply", bone=BONES.index),
        benchmarks="results/benchmarks.csv",
        targets=target_files(),
    output:
        torso=report("results/torso.png", caption="../report/torso.rst", category="Torso"),
        histograms=report("results/thickness_histograms.png", caption="../report/histograms.rst", category="Validation"),
        benchmark_plot=report("results/benchmarks.png", caption="../report/benchmarks.rst", category="Benchmarks"),
    log:
        "logs/figures.log",
    benchmark:
        "benchmarks/figures.tsv"
    conda:
        "../envs/bonepipe.yaml"
    threads: 1
    resources:
        # every bone's display copy in VTK at once
        mem_mb=job_mem_mb(figures_mem_mb(len(BONES), config["report"]["preview_faces"])),
    params:
        cli=BONEPIPE,
        axes=" ".join(bone_axes(bone) for bone in BONES.index),
    shell:
        "{params.cli} figures --bone all --targets {input.targets} --benchmarks {input.benchmarks}"
        " --histograms {output.histograms} --torso {output.torso} --benchmark-plot {output.benchmark_plot}"
        " --metrics {input.metrics} --previews {input.previews} --axes {params.axes} --log {log}"


rule density_scan:
    """The density scan's bones side by side (config density_scan: true): table and figure."""
    input:
        metrics=expand("results/{bone}/metrics.json", bone=BONES.index),
        images=expand("results/{bone}/thickness.png", bone=BONES.index),
    output:
        csv="results/density_scan/density_scan.csv",
        figure=report(
            "results/density_scan/density_scan.png", caption="../report/density_scan.rst", category="Density scan"
        ),
    log:
        "logs/density_scan.log",
    benchmark:
        "benchmarks/density_scan.tsv"
    conda:
        "../envs/bonepipe.yaml"
    threads: 1
    resources:
        mem_mb=job_mem_mb(500),
    params:
        cli=BONEPIPE,
        targets=",".join(bv_tv_target_text(b) for b in BONES.index),
        voxel=config["validate"]["subvolume_voxel_mm"],
    shell:
        "{params.cli} density-scan --bone all --metrics {input.metrics} --images {input.images}"
        " --targets-pct {params.targets} --voxel-mm {params.voxel} --csv {output.csv} --figure {output.figure} --log {log}"
