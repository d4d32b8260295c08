# The imaging pilot (target `ct`): each bone of config ct.bones in a body section, scanned by each
# CT system with XCIST (envs/ct.yaml; ./run.sh installs it) and reconstructed as config ct.recons asks.
CT = config["ct"]


def ct_images(wildcards):
    """The pilot's images; checked only when the target is asked for (the bones must be in the sheet)."""
    unknown = sorted(set(CT["bones"]) - set(BONES.index))
    if unknown:
        raise ValueError(f"config ct.bones: not in the bone sheet: {unknown}")
    return expand(
        "results/ct/{bone}/{system}_{recon}.nii.gz",
        bone=CT["bones"],
        system=list(CT["systems"]),
        recon=list(CT["recons"]),
    )


rule ct:
    """Every CT image of the pilot: results/ct/{bone}/{system}_{recon}.nii.gz in HU."""
    input:
        ct_images,


rule ctphantom:
    """The bone in a soft-tissue body section as XCIST's voxelized phantom (partial-volume fractions)."""
    input:
        outer="results/{bone}/outer.ply",
        inner="results/{bone}/inner.ply",
        trabecular="results/{bone}/trabecular.ply",
    output:
        phantom=directory("results/ct/{bone}/phantom"),
        info="results/ct/{bone}/phantom.json",
    log:
        "logs/{bone}/ctphantom.log",
    benchmark:
        "benchmarks/{bone}/ctphantom.tsv"
    conda:
        "../envs/ct.yaml"
    threads: 1
    resources:
        mem_mb=lambda wildcards, attempt: 6000 * attempt,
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
        info="results/ct/{bone}/phantom.json",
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
        mem_mb=lambda wildcards, attempt: 4000 * attempt,
    params:
        cli=BONEPIPE,
        ct=lambda wildcards: json.dumps(CT),
        seed=config["seed"],
        axes=lambda wildcards: bone_axes(wildcards.bone),
    shell:
        "{params.cli} ctsim --bone {wildcards.bone} --phantom {input.phantom}/phantom.json"
        " --phantom-info {input.info} --system {wildcards.system} --ct-config {params.ct:q}"
        " --out-dir results/ct/{wildcards.bone} --info {output.info} --seed {params.seed}"
        " --threads {threads} --axes {params.axes} --log {log}"
