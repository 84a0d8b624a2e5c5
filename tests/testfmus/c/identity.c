/*
 * identity.c - the identity of one FMU, the only file compiled with its model identifier and
 * token (kit.py passes -DKIT_MODEL_IDENTIFIER="..." -DKIT_TOKEN="..." read from the model
 * description), so that kit.c and fmi2.c / fmi3.c are compiled once per FMI version.
 */
#include "kit.h"

#if !defined(KIT_MODEL_IDENTIFIER) || !defined(KIT_TOKEN)
#error "compile with -DKIT_MODEL_IDENTIFIER=\"<modelIdentifier>\" -DKIT_TOKEN=\"<token>\""
#endif

const char kit_identifier[] = KIT_MODEL_IDENTIFIER;
const char kit_token[] = KIT_TOKEN;
