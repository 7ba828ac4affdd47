/* The JSON grammar of RFC 8259, read in place. */
#include "json_scan.h"

#include <stdlib.h>
#include <string.h>

#define MAX_DEPTH 64

static const char *ws(const char *p, const char *end)
{
    while (p < end && (*p == ' ' || *p == '\t' || *p == '\n' || *p == '\r'))
        p++;
    return p;
}

static int is_digit(char c) { return c >= '0' && c <= '9'; }

static int hex_value(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

static const char *skip_string(const char *p, const char *end)
{
    if (p >= end || *p != '"')
        return NULL;
    for (p++; p < end; p++) {
        unsigned char c = (unsigned char)*p;
        if (c == '"')
            return p + 1;
        if (c < 0x20)
            return NULL;
        if (c == '\\') {
            if (++p >= end)
                return NULL;
            if (*p == 'u') {
                int i;
                for (i = 0; i < 4; i++)
                    if (++p >= end || hex_value(*p) < 0)
                        return NULL;
            } else if (!strchr("\"\\/bfnrt", *p)) {
                return NULL;
            }
        }
    }
    return NULL;
}

static const char *skip_number(const char *p, const char *end)
{
    if (p < end && *p == '-')
        p++;
    if (p >= end || !is_digit(*p))
        return NULL;
    if (*p == '0')
        p++;
    else
        while (p < end && is_digit(*p))
            p++;
    if (p < end && *p == '.') {
        if (++p >= end || !is_digit(*p))
            return NULL;
        while (p < end && is_digit(*p))
            p++;
    }
    if (p < end && (*p == 'e' || *p == 'E')) {
        p++;
        if (p < end && (*p == '+' || *p == '-'))
            p++;
        if (p >= end || !is_digit(*p))
            return NULL;
        while (p < end && is_digit(*p))
            p++;
    }
    return p;
}

static const char *skip_literal(const char *p, const char *end, const char *word)
{
    size_t n = strlen(word);
    return (size_t)(end - p) >= n && memcmp(p, word, n) == 0 ? p + n : NULL;
}

static const char *skip(const char *p, const char *end, int depth)
{
    if (depth > MAX_DEPTH || p >= end)
        return NULL;
    switch (*p) {
    case '"':
        return skip_string(p, end);
    case 't':
        return skip_literal(p, end, "true");
    case 'f':
        return skip_literal(p, end, "false");
    case 'n':
        return skip_literal(p, end, "null");
    case '[':
        p = ws(p + 1, end);
        if (p < end && *p == ']')
            return p + 1;
        for (;;) {
            p = skip(p, end, depth + 1);
            if (!p)
                return NULL;
            p = ws(p, end);
            if (p >= end)
                return NULL;
            if (*p == ']')
                return p + 1;
            if (*p != ',')
                return NULL;
            p = ws(p + 1, end);
        }
    case '{':
        p = ws(p + 1, end);
        if (p < end && *p == '}')
            return p + 1;
        for (;;) {
            p = skip_string(p, end);
            if (!p)
                return NULL;
            p = ws(p, end);
            if (p >= end || *p != ':')
                return NULL;
            p = skip(ws(p + 1, end), end, depth + 1);
            if (!p)
                return NULL;
            p = ws(p, end);
            if (p >= end)
                return NULL;
            if (*p == '}')
                return p + 1;
            if (*p != ',')
                return NULL;
            p = ws(p + 1, end);
        }
    default:
        return skip_number(p, end);
    }
}

const char *json_skip_value(const char *p, const char *end) { return skip(p, end, 0); }

int json_valid(const char *p, const char *end)
{
    p = json_skip_value(ws(p, end), end);
    return p != NULL && ws(p, end) == end;
}

const char *json_member(const char *obj, const char *end, const char *key)
{
    const char *p = ws(obj, end);
    size_t n = strlen(key);
    if (p >= end || *p != '{')
        return NULL;
    p = ws(p + 1, end);
    if (p < end && *p == '}')
        return NULL;
    for (;;) {
        const char *k = p, *after = skip_string(p, end);
        if (!after)
            return NULL;
        p = ws(after, end);
        if (p >= end || *p != ':')
            return NULL;
        p = ws(p + 1, end);
        /* keys with escapes never match: the link's keys are plain ASCII */
        if ((size_t)(after - k) == n + 2 && memcmp(k + 1, key, n) == 0)
            return p;
        p = json_skip_value(p, end);
        if (!p)
            return NULL;
        p = ws(p, end);
        if (p >= end || *p != ',')
            return NULL;
        p = ws(p + 1, end);
    }
}

const char *json_array_first(const char *p, const char *end)
{
    p = ws(p, end);
    if (p >= end || *p != '[')
        return NULL;
    p = ws(p + 1, end);
    return p < end && *p != ']' ? p : NULL;
}

const char *json_array_next(const char *elem, const char *end)
{
    const char *p = json_skip_value(elem, end);
    if (!p)
        return NULL;
    p = ws(p, end);
    if (p >= end || *p != ',')
        return NULL;
    return ws(p + 1, end);
}

int json_number(const char *p, const char *end, double *out)
{
    char buf[64];
    const char *q = skip_number(p, end);
    if (!q || (size_t)(q - p) >= sizeof buf)
        return -1;
    memcpy(buf, p, (size_t)(q - p));
    buf[q - p] = '\0';
    *out = strtod(buf, NULL);            /* correctly rounded: the same double Python wrote */
    return 0;
}

int json_string(const char *p, const char *end, char *out, size_t cap)
{
    const char *q = skip_string(p, end);
    size_t n = 0;
    if (!q || cap == 0)
        return -1;
    for (p++; p < q - 1; p++) {
        char c = *p;
        if (c == '\\') {
            c = *++p;
            switch (c) {
            case 'b': c = '\b'; break;
            case 'f': c = '\f'; break;
            case 'n': c = '\n'; break;
            case 'r': c = '\r'; break;
            case 't': c = '\t'; break;
            case 'u': {
                int v = hex_value(p[1]) << 12 | hex_value(p[2]) << 8 | hex_value(p[3]) << 4 | hex_value(p[4]);
                c = v < 0x80 ? (char)v : '?';
                p += 4;
                break;
            }
            default: break;                 /* \" \\ \/ */
            }
        }
        if (n + 1 >= cap)
            return -1;
        out[n++] = c;
    }
    out[n] = '\0';
    return 0;
}
