"""servoforge.models"""
