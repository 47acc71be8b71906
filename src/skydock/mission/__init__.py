"""The full deploy–sortie–return–recover–descend mission: traces, campaigns, logs and video."""
