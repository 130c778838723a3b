"""Safety benchmarks: ``python -m benchmarks.safety.<script>`` from the repository root
(see ``benchmarks/README.md``)."""
