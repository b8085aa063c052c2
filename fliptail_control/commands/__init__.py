"""The commands of ``fliptail``: each module holds its commands' parsers beside their handlers."""
