# (layer: ros)
