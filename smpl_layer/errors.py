"""Exceptions raised by the body layer; messages name the file and the key."""


class BodyModelError(ValueError):
    """A model file is missing, unreadable or malformed."""


class InputError(ValueError):
    """Pose, shape or translation arrays passed to a model are malformed."""
