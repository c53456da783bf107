/* @ABSENT@/in-a-comment is not a dependency */
#include <stdio.h>
#include <stdlib.h>
int main(void)
{
    char cmd[100];
    snprintf(cmd, sizeof cmd, "xxd '%s' | head -1", "@ABSENT@/c-here");
    return system(cmd);
}
