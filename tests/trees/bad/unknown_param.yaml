version: 1
root:
  timeout:
    secnds: 2.0
    child: {succeed: {}}
