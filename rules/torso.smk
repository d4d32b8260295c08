rule torso:
    """Write one built-in torso bone (outer cortical surface, mm, torso frame)."""
    output:
        "resources/bones/{bone}.stl",
    log:
        "logs/{bone}/torso.log",
    benchmark:
        "benchmarks/{bone}/torso.tsv"
    params:
        scale=config["torso_scale"],
    threads: 1
    resources:
        mem_mb=1000,
    conda:
        "../envs/bonepipe.yaml"
    shell:
        "{BONEPIPE} torso --bone {wildcards.bone} --scale {params.scale} --out {output} --log {log}"
