#include <stdio.h>

#include "check.h"

int main() {
  int n = 0;
  // Registration order is reversed; run in declaration order.
  check::Test* list[256];
  for (check::Test* t = check::head(); t; t = t->next) list[n++] = t;
  for (int i = n - 1; i >= 0; --i) {
    const int before = check::failures();
    list[i]->fn();
    printf("%-44s %s\n", list[i]->name, check::failures() == before ? "ok" : "FAILED");
  }
  printf("%d tests, %d checks, %d failures\n", n, check::checks(), check::failures());
  return check::failures() ? 1 : 0;
}
