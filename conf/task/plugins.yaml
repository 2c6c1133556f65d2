# List every registered plugin with its kind and source.
name: plugins
