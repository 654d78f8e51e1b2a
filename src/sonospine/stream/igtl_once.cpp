#include "sonospine/stream/igtl_once.hpp"

#include <igtlMessageHeader.h>

namespace sonospine::stream::detail {

void initialiseIgtlOnce() {
  // A function-local static is initialised exactly once, thread-safely.
  static const bool initialised = [] {
    igtl::MessageHeader::New();
    return true;
  }();
  (void)initialised;
}

}  // namespace sonospine::stream::detail
