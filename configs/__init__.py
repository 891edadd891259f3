"""The shipped YAML configs; the wheel installs this folder as the resource package `hybridplan._configs`."""
