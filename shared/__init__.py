"""Code both sides import: message types and their CDR encoding, Zenoh keys, SE(3) and time helpers.

No I/O and no threads live here.
"""
