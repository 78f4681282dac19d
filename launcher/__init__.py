"""Starting Genu's processes together (`genu demo`): the one place that may import both the
controller and the backend, which never import each other."""
