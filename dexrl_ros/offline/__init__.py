"""Offline tools on recorded bags: ``dexrl bag info``, ``dexrl bag plot``, ``dexrl learn``."""
