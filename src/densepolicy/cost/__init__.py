"""What a run costs: the latency stage, parameter counts, benchmarks against the FLOP floor, the GPU check
and a profile's CPU-hour budget; one training-step timer (`bench.training_step`) serves them all."""
