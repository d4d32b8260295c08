rule calibrate:
    """Structure settings per bone type toward the centre of its ranges, searched on cubes of bone
    (run on demand: snakemake calibrate; the values in config/config.yaml come from it)."""
    input:
        targets=target_files(),
    output:
        types=[f"results/calibration/{t}.yaml" for t in CALIBRATED_TYPES],
        grid="results/calibration/grid.csv",
    log:
        "logs/calibrate.log",
    benchmark:
        "benchmarks/calibrate.tsv"
    conda:
        "../envs/bonepipe.yaml"
    threads: 1
    resources:
        mem_mb=job_mem_mb(4000),
    params:
        cli=BONEPIPE,
        settings=calibration_settings,
    shell:
        "{params.cli} calibrate --bone all --targets {input.targets} --settings {params.settings:q}"
        " --out {output.types} --grid {output.grid} --log {log}"
