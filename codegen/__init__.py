"""servoforge.codegen"""
