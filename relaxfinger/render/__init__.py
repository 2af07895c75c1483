"""Writing what relaxfinger computed: the report of a solve, the folders of a sweep and of a comparison."""
