"""Speed benchmarks: ``python -m benchmarks.speed.<script>`` from the repository root
(see ``benchmarks/README.md``)."""
