"""The workflow's stages as functions of files (`steps`), and the runner the rule
adapters in scripts/ call (`stage.run_rule`)."""
