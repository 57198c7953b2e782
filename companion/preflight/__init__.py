"""Pre-flight checks (`companion doctor`): facts measured on a link and on the host
(`mavlink_facts`, `host_facts`), judged by pure checks (`checks`)."""
