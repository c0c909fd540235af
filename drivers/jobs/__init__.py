"""Print jobs: job folders (manifest, profile copies) and the crash-safe per-tile journal."""
