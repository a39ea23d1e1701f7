"""The job: settings, inputs, journal, chunk scoring and the subcommands built on them."""
