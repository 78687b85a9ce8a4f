"""Running audits: one log through the stages (`pipeline`), many logs (`runner`), and what a
run leaves behind (`summary`, `run_summary`)."""
