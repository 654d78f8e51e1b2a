#pragma once
// OpenIGTLink 1.11 creates its object-factory registry lazily, on the first
// New() of any of its objects, without a lock: two threads creating their
// first objects at the same time both allocate it and one copy is lost
// (LeakSanitizer reports it). IgtlServer::start() and IgtlClient::start() call
// this on the caller's thread, before their own thread uses OpenIGTLink.
namespace sonospine::stream::detail {

void initialiseIgtlOnce();

}  // namespace sonospine::stream::detail
