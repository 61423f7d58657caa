"""Studies of the method, beside the workflow's own results: the accuracy benchmark
(`accuracy`, its scenario design `design`, the observation-level simulator
`obsim`) and the speed benchmark (`speed_benchmark`, with its measuring tools
`speed`)."""
