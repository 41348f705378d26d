"""Applications of the library: training, evaluation, the paper's experiments, figures, benchmarks."""
