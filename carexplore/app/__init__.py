"""The application: command line, single runs and their files, comparisons and sweeps, the
rerun recording (the only rerun importer) and run review."""
