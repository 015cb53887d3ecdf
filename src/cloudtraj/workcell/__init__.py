"""workcell layer."""
