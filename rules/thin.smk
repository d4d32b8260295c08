rule thin:
    """Shape-diameter-function thinning, realized as a level set; the result is checked again
    (closed and oriented; marching cubes makes no self-intersections)."""
    input:
        mesh="results/{bone}/work/repaired.ply",
        anchor="results/{bone}/work/anchor.ply",
        inner="results/{bone}/inner.ply",
        waves="results/{bone}/work/waves.npz",
        shape="results/{bone}/work/shape.json",
    output:
        mesh=temp("results/{bone}/work/thinned.ply"),
        info="results/{bone}/work/thin.json",
    log:
        "logs/{bone}/thin.log",
    benchmark:
        "benchmarks/{bone}/thin.tsv"
    priority: bone_priority
    conda:
        "../envs/bonepipe.yaml"
    # one thread: on a 2-core machine a 2-thread job would wait for, then idle, a core another
    # bone's job could use; it borrows the other core while that stands idle (borrow_idle_cores),
    # and uses more where a cluster profile or --set-threads thin=N gives them
    threads: 1
    resources:
        mem_mb=mem_mb("thin"),
        runtime=runtime_min("thin"),
        # a resource, not a param: the results do not depend on it, so a change reruns nothing
        most_threads=most_threads,
    params:
        cli=BONEPIPE,
        options=thin_options,
    shell:
        "{params.cli} thin --bone {wildcards.bone} --mesh {input.mesh} --anchor {input.anchor} --inner {input.inner}"
        " --waves {input.waves} --out {output.mesh} --info {output.info} {params.options}"
        " --threads {threads} --most-threads {resources.most_threads} --log {log}"
