"""The native FMI 2.0 layer of the project's FMUs (C sources and their build helper); docs/native.md."""
