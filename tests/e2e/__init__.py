"""Browser end-to-end tests. A package, so that the stack and the browser its conftest starts
(package-scoped) stop when these tests end, instead of running on beside the timing-sensitive
integration tests that follow."""
