"""bonepipe.heap: freed blocks kept in the heap are reused without being faulted in again."""

import subprocess
import sys
import textwrap

import pytest

from bonepipe.heap import retain_freed_memory

# in a process of its own: the setting holds for the whole process
_PROBE = textwrap.dedent(
    """
    import ctypes, resource, sys
    if sys.argv[1] == "retain":
        from bonepipe.heap import retain_freed_memory
        assert retain_freed_memory()
    size = 256 << 20
    libc = ctypes.CDLL("libc.so.6")
    libc.malloc.restype = ctypes.c_void_p
    libc.malloc.argtypes = [ctypes.c_size_t]
    libc.free.argtypes = [ctypes.c_void_p]
    def touched():
        block = libc.malloc(size)
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        ctypes.memset(block, 1, size)
        faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
        libc.free(block)
        return faults
    touched()
    print(touched())
    """
)


def _faults_on_the_second_block(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", _PROBE, mode], capture_output=True, text=True, check=True)
    return int(out.stdout.split()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_a_freed_block_is_reused_without_faulting_its_pages_in_again():
    # 256 MB is 65,536 pages of 4 kB (or 128 huge pages): mapped anew each time by default
    assert _faults_on_the_second_block("default") >= 100
    assert _faults_on_the_second_block("retain") < 10


@pytest.mark.parametrize("threshold", [0, -1, 2**31])
def test_thresholds_outside_mallopts_range_are_refused(threshold):
    with pytest.raises(ValueError, match="threshold"):
        retain_freed_memory(mmap_threshold_bytes=threshold)


def _ply_header(path, faces):
    path.write_text(
        "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
        f"property float z\nelement face {faces}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    return str(path)


def test_clip_assemble_and_render_keep_freed_memory_up_to_their_face_limit(tmp_path, monkeypatch):
    from bonepipe import cli

    kept = []
    monkeypatch.setattr(cli, "retain_freed_memory", lambda mmap_b, trim_b: kept.append((mmap_b, trim_b)))
    rib = _ply_header(tmp_path / "rib.ply", 59_000_000)
    scapula = _ply_header(tmp_path / "scapula.ply", 113_000_000)
    cli._keep_freed_memory("clip", scapula)
    cli._keep_freed_memory("assemble", rib)
    cli._keep_freed_memory("render", scapula)
    assert kept == [(1 << 30, 1 << 30)] * 3
    cli._keep_freed_memory("assemble", scapula)  # a scapula's assemble: glibc's defaults
    cli._keep_freed_memory("thin", rib)
    assert len(kept) == 3
