rule torso:
    """Write one built-in torso bone (outer cortical surface, mm, torso frame)."""
    output:
        "resources/bones/{bone}.stl",
    log:
        "logs/{bone}/torso.log",
    benchmark:
        "benchmarks/{bone}/torso.tsv"
    conda:
        "../envs/bonepipe.yaml"
    threads: 1
    resources:
        mem_mb=1000,
    params:
        cli=BONEPIPE,
        scale=config["torso_scale"],
    shell:
        "{params.cli} torso --bone {wildcards.bone} --scale {params.scale} --out {output} --log {log}"
