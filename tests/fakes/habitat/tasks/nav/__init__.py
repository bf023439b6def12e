"""Part of the habitat-lab stand-in (see ``habitat/__init__.py``)."""
