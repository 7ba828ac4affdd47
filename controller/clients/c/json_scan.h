/* A small JSON reader for the link's handshake messages: it finds members and reads numbers,
 * strings and arrays in place, without building a tree or allocating. Every function takes the
 * end of the text and never reads past it; malformed JSON gives NULL or -1. Plain C99. */
#ifndef PC_JSON_SCAN_H
#define PC_JSON_SCAN_H

#include <stddef.h>

/* p at the start of a value: returns the first byte after it, or NULL if it is malformed. */
const char *json_skip_value(const char *p, const char *end);

/* 1 if [p, end) is exactly one JSON value (surrounded by white space only). */
int json_valid(const char *p, const char *end);

/* obj at an object '{': returns the start of the value of member `key`, or NULL. */
const char *json_member(const char *obj, const char *end, const char *key);

/* Walk an array: json_array_first(p at '[') gives the first element or NULL (empty or malformed);
 * json_array_next(element) gives the next one or NULL at the end. */
const char *json_array_first(const char *p, const char *end);
const char *json_array_next(const char *elem, const char *end);

/* p at a number: 0 and *out set, or -1. */
int json_number(const char *p, const char *end, double *out);

/* p at a string: decodes it into out (NUL-terminated, at most cap - 1 bytes; \uXXXX outside
 * ASCII becomes '?'): 0, or -1 if malformed or too long. */
int json_string(const char *p, const char *end, char *out, size_t cap);

#endif
