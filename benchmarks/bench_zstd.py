"""zstd settings for a log's chunks: time and size on the chunks pipeloc writes.

Simulates a log (``--steps``, default 10 000, seed 3, L-Town), localizes it
with the hybrid filter, and with the continuous filter logging 50 particles
a step, then decompresses the full chunks (512 KiB of messages) of each and
compresses them again in this process with each setting: zstd's level 3 (the
mcap library's), level 1, and level 1 with hash tables of 2^11 to 2^13
entries (pipeloc's: ``writer.zstd_compressor()``). Each figure is the best
of ``--repeat`` passes over the chunks, in CPU time.

    python benchmarks/bench_zstd.py          # writes benchmarks/results/zstd.json
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import zstandard
from mcap.records import Chunk
from mcap.stream_reader import StreamReader

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import record  # noqa: E402  (benchmarks/record.py)

from pipeloc_cli.logs.writer import CHUNK_SIZE, zstd_compressor  # noqa: E402

SETTINGS = {
    "level 3 (mcap's)": lambda: zstandard.ZstdCompressor(level=3),
    "level 1": lambda: zstandard.ZstdCompressor(level=1),
    **{f"level 1, hash_log {h}": (lambda h=h: zstandard.ZstdCompressor(
        compression_params=zstandard.ZstdCompressionParameters.from_level(1, hash_log=h))) for h in (11, 12, 13)},
    "pipeloc (writer.zstd_compressor)": zstd_compressor,
}


def full_chunks(path: Path) -> list[bytes]:
    with open(path, "rb") as f:
        chunks = [c for c in StreamReader(f, emit_chunks=True).records if isinstance(c, Chunk)]
    data = [zstandard.ZstdDecompressor().decompress(c.data) for c in chunks]
    return [d for d in data if len(d) >= CHUNK_SIZE]


def run(cmd: list) -> None:
    from click.testing import CliRunner

    from pipeloc_cli.cli import main

    r = CliRunner().invoke(main, cmd)
    if r.exit_code != 0:
        raise SystemExit(r.output)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "zstd.json"))
    a = ap.parse_args(argv)
    if a.steps < 1 or a.repeat < 1:
        ap.error("--steps and --repeat must be at least 1")
    logs = {}
    with tempfile.TemporaryDirectory() as tmp:
        sim, hyb, con = (Path(tmp) / n for n in ("sim.mcap", "hybrid.mcap", "continuous.mcap"))
        run(["simulate", "--seed", "3", "--steps", str(a.steps), "-o", str(sim)])
        run(["localize", str(sim), "--filter", "hybrid", "-o", str(hyb)])
        run(["localize", str(sim), "--filter", "continuous", "--particles-topic", "50", "-o", str(con)])
        for name, p in (("simulate", sim), ("localize, hybrid", hyb), ("localize, continuous, 50 particles", con)):
            logs[name] = full_chunks(p)
    results = {}
    for log, chunks in logs.items():
        if not chunks:
            raise SystemExit(f"{log}: no full chunk; give more --steps")
        raw = sum(map(len, chunks))
        results[log] = {"chunks": len(chunks)}
        for name, make in SETTINGS.items():
            c, best = make(), float("inf")
            for _ in range(a.repeat):
                t = time.process_time()
                size = sum(len(c.compress(ch)) for ch in chunks)
                best = min(best, time.process_time() - t)
            results[log][name] = {"ms_per_chunk": best / len(chunks) * 1e3, "ratio": size / raw}
            print(f"{log:38s} {name:34s} {best / len(chunks) * 1e3:6.3f} ms a chunk  {size / raw:.4f} of its size",
                  flush=True)
    record.write(a.out, {"command": "python benchmarks/bench_zstd.py " + " ".join(sys.argv[1:] if argv is None else argv),
                         "machine": record.machine(), "steps": a.steps, "repeat": a.repeat, "results": results})


if __name__ == "__main__":
    main()
