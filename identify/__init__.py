"""servoforge.identify"""
