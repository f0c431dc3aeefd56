"""servoforge.design"""
