"""The job: settings, inputs, journal, chunk scoring and the benchmark subcommands."""
