"""ripcli benchmarks: `make bench` (full) and `make bench-quick` run bench.run and write docs/benchmarks.md."""
