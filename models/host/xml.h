/* A minimal, non-validating XML reader for modelDescription.xml: elements, attributes
 * and the five predefined entities plus character references. Text content, comments,
 * processing instructions and CDATA are skipped; a DOCTYPE is refused (an FMU needs none,
 * and entity definitions are how XML bombs work). */
#ifndef HOST_XML_H
#define HOST_XML_H

#include <stddef.h>

typedef struct XmlNode {
    char *name;
    char **attr; /* name, value, name, value, ... */
    size_t n_attr;
    struct XmlNode **child;
    size_t n_child;
    int line; /* of the start tag */
} XmlNode;

/* Parse the file; NULL on failure with a message "file:line: what" in err. */
XmlNode *xml_parse_file(const char *path, char *err, size_t err_size);
void xml_free(XmlNode *n);
const char *xml_attr(const XmlNode *n, const char *name);
/* the first child with this name, or NULL */
const XmlNode *xml_child(const XmlNode *n, const char *name);

#endif
