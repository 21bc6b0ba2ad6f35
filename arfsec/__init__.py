"""arfsec: a security- and DRM-aware package manager for MPEG ARF avatars (ISO/IEC 23090-39)."""

__version__ = "0.1.0"
