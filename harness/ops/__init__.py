"""Operations over runs: engine isolation, nightly runs, history, sweeps, benchmarks."""
