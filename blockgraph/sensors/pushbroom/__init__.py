"""sensors/pushbroom"""
