# The imaging pilot (target `ct`): each bone of config ct.bones in a body section, scanned by each
# CT system with XCIST (envs/ct.yaml; ./run.sh installs it) and reconstructed as config ct.recons asks.
rule ct:
    """The imaging pilot: every CT image (results/ct/{bone}/{system}_{recon}.nii.gz, HU), the table and figures."""
    input:
        ct_images,
        "results/ct/image_vs_truth.csv",


rule ctphantom:
    """The bone in a soft-tissue body section as XCIST's voxelized phantom (partial-volume fractions)."""
    input:
        outer="results/{bone}/outer.ply",
        inner="results/{bone}/inner.ply",
        trabecular="results/{bone}/trabecular.ply",
    output:
        phantom=directory("results/ct/{bone}/phantom"),
        info="results/ct/{bone}/phantom_info.json",
    log:
        "logs/{bone}/ctphantom.log",
    benchmark:
        "benchmarks/{bone}/ctphantom.tsv"
    conda:
        "../envs/ct.yaml"
    threads: 1
    resources:
        mem_mb=job_mem_mb(6000),
        runtime=lambda wildcards, attempt: 30 * attempt,
    params:
        cli=BONEPIPE,
        ct=CT,
    shell:
        "{params.cli} ctphantom --bone {wildcards.bone} --outer {input.outer} --inner {input.inner}"
        " --trabecular {input.trabecular} --out {output.phantom}/phantom.json --info {output.info}"
        " --slab-mm {params.ct[slab_mm]} --voxel-size-mm {params.ct[voxel_size_mm]}"
        " --supersample {params.ct[supersample]} --body-diameter-mm {params.ct[body_diameter_mm]}"
        " --body-voxel-mm {params.ct[body_voxel_mm]} --log {log}"


rule ctsim:
    """One CT system's scan of the phantom (XCIST), each reconstruction in HU."""
    input:
        phantom="results/ct/{bone}/phantom",
        info="results/ct/{bone}/phantom_info.json",
    output:
        images=[f"results/ct/{{bone}}/{{system}}_{recon}.nii.gz" for recon in CT["recons"]],
        info="results/ct/{bone}/{system}.json",
    log:
        "logs/{bone}/ctsim_{system}.log",
    benchmark:
        "benchmarks/{bone}/ctsim_{system}.tsv"
    wildcard_constraints:
        system="|".join(CT["systems"]),
    conda:
        "../envs/ct.yaml"
    threads: 2
    resources:
        mem_mb=job_mem_mb(4000),
        runtime=lambda wildcards, attempt: 180 * attempt,  # PCD_UHR full-size T9: 30 min here
    params:
        cli=BONEPIPE,
        ct=lambda wildcards: json.dumps(CT),
        seed=config["seed"],
        axes=lambda wildcards: bone_axes(wildcards.bone),
    shell:
        "{params.cli} ctsim --bone {wildcards.bone} --phantom {input.phantom}/phantom.json"
        " --phantom-info {input.info} --system {wildcards.system} --ct-config {params.ct:q}"
        " --out-dir $(dirname {output.info}) --info {output.info} --seed {params.seed}"
        " --threads {threads} --axes {params.axes} --log {log}"


rule ctmorph:
    """BV/TV, Tb.Th, Tb.Sp and Conn.D of each CT image of a bone against the truth in the same region."""
    input:
        inner="results/{bone}/inner.ply",
        trabecular="results/{bone}/trabecular.ply",
        images=lambda wildcards: ct_bone_images(wildcards.bone),
    output:
        table="results/ct/{bone}/image_vs_truth.csv",
        panels="results/ct/{bone}/panels.npz",
        info="results/ct/{bone}/ctmorph.json",
    log:
        "logs/{bone}/ctmorph.log",
    benchmark:
        "benchmarks/{bone}/ctmorph.tsv"
    conda:
        "../envs/ct.yaml"
    threads: 1
    resources:
        mem_mb=job_mem_mb(4000),
        runtime=lambda wildcards, attempt: 60 * attempt,
    params:
        cli=BONEPIPE,
        ct=CT,
        axes=lambda wildcards: bone_axes(wildcards.bone),
    shell:
        "{params.cli} ctmorph --bone {wildcards.bone} --inner {input.inner} --trabecular {input.trabecular}"
        " --images {input.images} --out {output.table} --panels {output.panels} --info {output.info}"
        " --threshold-hu {params.ct[threshold_hu]} --effective-kev {params.ct[protocol][effective_kev]}"
        " --analysis-voxel-mm {params.ct[analysis_voxel_mm]} --roi-mm {params.ct[roi_mm]}"
        " --roi-margin-mm {params.ct[roi_margin_mm]} --axes {params.axes} --log {log}"


rule ctreport:
    """The pilot's table (image against truth, bias %, MTF50/MTF10) and figures (as the paper's Fig. 8)."""
    input:
        tables=expand("results/ct/{bone}/image_vs_truth.csv", bone=CT["bones"]),
        scans=expand("results/ct/{bone}/{system}.json", bone=CT["bones"], system=list(CT["systems"])),
        panels=expand("results/ct/{bone}/panels.npz", bone=CT["bones"]),
    output:
        table="results/ct/image_vs_truth.csv",
        panel="results/ct/panels.png",
        mtf="results/ct/mtf.png",
    log:
        "logs/ctreport.log",
    benchmark:
        "benchmarks/ctreport.tsv"
    conda:
        "../envs/ct.yaml"
    threads: 1
    resources:
        mem_mb=job_mem_mb(2000),
    params:
        cli=BONEPIPE,
    shell:
        "{params.cli} ctreport --morphometry {input.tables} --scans {input.scans} --panels {input.panels}"
        " --out {output.table} --panel-png {output.panel} --mtf-png {output.mtf} --log {log}"
