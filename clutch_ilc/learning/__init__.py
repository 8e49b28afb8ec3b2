"""The learning run: the loop over trials (`loop`), the methods it can run
(`methods`), the initial input (`profiles`), SPEC §7 metrics, checkpoints for
resume, and the report (summary, per-trial files, figures)."""
