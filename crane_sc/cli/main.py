def main(argv=None):
    print("crane-sc")
    return 0
