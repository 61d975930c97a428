"""The command-line programs: saccade-agent (the orchestrator) and saccade-replay."""
