/* A tiny JSON reader for the test programs only (golden vectors): objects, arrays, strings without
 * escapes other than \" and \\, numbers, true/false/null. Not for the firmware. */
#ifndef JSON_MINI_H
#define JSON_MINI_H

#include <stddef.h>

typedef enum { J_NULL, J_BOOL, J_NUM, J_STR, J_ARR, J_OBJ } jtype_t;

typedef struct jv {
    jtype_t type;
    double num;
    char *str;          /* J_STR; key for members of an object */
    char *key;
    struct jv *child;   /* first element/member */
    struct jv *next;
} jv_t;

jv_t *json_parse(const char *text);
void json_free(jv_t *v);
jv_t *json_get(const jv_t *obj, const char *key);
size_t json_len(const jv_t *arr);
jv_t *json_at(const jv_t *arr, size_t i);
char *read_file(const char *path);

#endif
