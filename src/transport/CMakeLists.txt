# (layer: transport)
