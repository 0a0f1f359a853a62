"""Training of the default pose network (VOFlowRes on DIS / exact synthetic flow), its data and its evaluation."""
