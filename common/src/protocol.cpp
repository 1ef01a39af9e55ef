#include "lancio/common/protocol.hpp"
