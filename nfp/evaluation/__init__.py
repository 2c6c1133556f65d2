"""The evaluation layer: the test protocol, benchmarks and figures."""
